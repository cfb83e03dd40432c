#include "sulvio/learning/registry.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <mutex>
#include <sstream>

#include "sulvio/learning/binned.hpp"
#include "sulvio/learning/geometric.hpp"
#include "sulvio/learning/multiview.hpp"
#include "sulvio/learning/uniform.hpp"

namespace sulvio::learning {
namespace {

std::string format_number(double v) {
  std::ostringstream os;
  os.precision(17);
  os << v;
  return os.str();
}

struct Registry {
  std::mutex m;
  std::vector<LearnerInfo> learners;
  template <typename L>
  void add(const char* name, const char* description) {
    learners.push_back({name, description, [](LearnerOptions& o) { return std::unique_ptr<UncertaintyLearner>(new L(o)); }});
  }
  Registry() {
    // The built-in learners: one line each.
    add<UniformLearner>("uniform", "one fixed pixel sigma for every observation (the paper's baseline)");
    add<GeometricLearner>("geometric", "covariance from the triangulation geometry of the landmark's views (the paper's Phase 1)");
    add<MultiviewLearner>("multiview", "empirical covariance of the per-view back-projections after each BA (the paper's Phase 2)");
    add<QualityLearner>("quality", "pixel noise per quality bin (level, KLT residual, camera) from leverage-corrected BA residuals");
    add<OracleLearner>("oracle", "the true error variance per quality bin, from the simulator's truth (simulated folders only)");
  }
};

Registry& registry() {
  static Registry r;
  return r;
}

}  // namespace

void LearnerOptions::refuse(const std::string& why) const { throw std::invalid_argument("learner '" + learner_ + "': " + why); }

void LearnerOptions::fail(const std::string& key, const std::string& what) const {
  throw std::invalid_argument("learner '" + learner_ + "', option '" + key + "': " + what);
}

const std::string* LearnerOptions::find(const std::string& key) {
  used_.push_back(key);
  const auto it = values_.find(key);
  return it == values_.end() ? nullptr : &it->second;
}

double LearnerOptions::number(const std::string& key, double default_value, double min, double max) {
  double v = default_value;
  if (const std::string* s = find(key)) {
    char* end = nullptr;
    errno = 0;
    v = std::strtod(s->c_str(), &end);
    if (s->empty() || end != s->c_str() + s->size() || errno != 0 || !std::isfinite(v)) fail(key, "expected a number, got '" + *s + "'");
  }
  if (!(v >= min && v <= max)) fail(key, "value " + format_number(v) + " is outside [" + format_number(min) + ", " + format_number(max) + "]");
  effective_[key] = format_number(v);
  return v;
}

int LearnerOptions::integer(const std::string& key, int default_value, int min, int max) {
  long v = default_value;
  if (const std::string* s = find(key)) {
    char* end = nullptr;
    errno = 0;
    v = std::strtol(s->c_str(), &end, 10);
    if (s->empty() || end != s->c_str() + s->size() || errno != 0) fail(key, "expected an integer, got '" + *s + "'");
  }
  if (v < min || v > max) fail(key, "value " + std::to_string(v) + " is outside [" + std::to_string(min) + ", " + std::to_string(max) + "]");
  effective_[key] = std::to_string(v);
  return static_cast<int>(v);
}

bool LearnerOptions::flag(const std::string& key, bool default_value) {
  bool v = default_value;
  if (const std::string* s = find(key)) {
    if (*s == "true") v = true;
    else if (*s == "false") v = false;
    else fail(key, "expected true or false, got '" + *s + "'");
  }
  effective_[key] = v ? "true" : "false";
  return v;
}

std::string LearnerOptions::choice(const std::string& key, const std::string& default_value, const std::vector<std::string>& choices) {
  std::string v = default_value;
  if (const std::string* s = find(key)) v = *s;
  if (std::find(choices.begin(), choices.end(), v) == choices.end()) {
    std::string list;
    for (const auto& c : choices) list += (list.empty() ? "" : ", ") + c;
    fail(key, "'" + v + "' is not one of: " + list);
  }
  effective_[key] = v;
  return v;
}

void LearnerOptions::check_all_used() const {
  for (const auto& [k, v] : values_) {
    if (std::find(used_.begin(), used_.end(), k) == used_.end()) {
      std::string known;
      for (const auto& [ek, ev] : effective_) known += (known.empty() ? "" : ", ") + ek;
      throw std::invalid_argument("learner '" + learner_ + "': unknown option '" + k + "' (known: " + (known.empty() ? "none" : known) + ")");
    }
  }
}

void register_learner(const std::string& name, const std::string& description, LearnerFactory make) {
  Registry& r = registry();
  std::lock_guard<std::mutex> lk(r.m);
  for (const auto& l : r.learners)
    if (l.name == name) throw std::invalid_argument("a learner named '" + name + "' is already registered");
  r.learners.push_back({name, description, std::move(make)});
}

std::vector<LearnerInfo> registered_learners() {
  Registry& r = registry();
  std::lock_guard<std::mutex> lk(r.m);
  return r.learners;
}

std::unique_ptr<UncertaintyLearner> make_learner(const std::string& name, const std::map<std::string, std::string>& options,
                                                 std::map<std::string, std::string>* effective, const LearnerContext& context) {
  std::string known;
  for (const LearnerInfo& l : registered_learners()) {
    if (l.name != name) {
      known += (known.empty() ? "" : ", ") + l.name;
      continue;
    }
    LearnerOptions o(name, options, context);
    std::unique_ptr<UncertaintyLearner> learner = l.make(o);
    o.check_all_used();
    if (effective) *effective = o.effective();
    return learner;
  }
  throw std::invalid_argument("unknown learner '" + name + "' (registered: " + known + ")");
}

}  // namespace sulvio::learning

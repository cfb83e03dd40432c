// Learners by name: `sulvio run --learner NAME`, options from the config's `learner.options` map.
//
// A learner reads its options through LearnerOptions' typed getters, each with its default and its
// valid range; a key the learner never reads, or a value that does not parse or is out of range, is
// refused with the learner's and the key's name. The getters also record the values in effect, which
// the run writes back into its config.yaml.
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "sulvio/learning/learner.hpp"

namespace sulvio::learning {

class LearnerOptions {
 public:
  LearnerOptions(std::string learner, std::map<std::string, std::string> values, LearnerContext context = {})
      : learner_(std::move(learner)), values_(std::move(values)), context_(std::move(context)) {}

  /// What the run provides besides options (the truth API on simulated folders).
  const LearnerContext& context() const { return context_; }
  /// Throws std::invalid_argument naming the learner (for a learner that cannot run on this input).
  [[noreturn]] void refuse(const std::string& why) const;

  /// A number in [min, max] (default if absent). Throws std::invalid_argument naming the key.
  double number(const std::string& key, double default_value, double min = -1e300, double max = 1e300);
  /// An integer in [min, max].
  int integer(const std::string& key, int default_value, int min = -(1 << 30), int max = 1 << 30);
  bool flag(const std::string& key, bool default_value);
  /// One of the given choices.
  std::string choice(const std::string& key, const std::string& default_value, const std::vector<std::string>& choices);

  /// Throws if a given key was never read (unknown to the learner).
  void check_all_used() const;
  /// Every option the learner read, with the value in effect (defaults included).
  const std::map<std::string, std::string>& effective() const { return effective_; }

 private:
  [[noreturn]] void fail(const std::string& key, const std::string& what) const;
  const std::string* find(const std::string& key);
  std::string learner_;
  std::map<std::string, std::string> values_;
  LearnerContext context_;
  std::map<std::string, std::string> effective_;
  std::vector<std::string> used_;
};

using LearnerFactory = std::function<std::unique_ptr<UncertaintyLearner>(LearnerOptions&)>;

struct LearnerInfo {
  std::string name, description;
  LearnerFactory make;
};

/// Register a learner under a name (throws std::invalid_argument if the name is taken).
void register_learner(const std::string& name, const std::string& description, LearnerFactory make);
/// Register class L, constructed from LearnerOptions&.
template <typename L>
void register_learner(const std::string& name, const std::string& description) {
  register_learner(name, description, [](LearnerOptions& o) { return std::unique_ptr<UncertaintyLearner>(new L(o)); });
}

/// Every registered learner (the built-in ones first), by name.
std::vector<LearnerInfo> registered_learners();

/// Make a learner by name with its options. Throws std::invalid_argument for an unknown name (the
/// message lists the known ones), an unknown option or a bad value. effective, if given, receives the
/// options in effect.
std::unique_ptr<UncertaintyLearner> make_learner(const std::string& name, const std::map<std::string, std::string>& options,
                                                 std::map<std::string, std::string>* effective = nullptr,
                                                 const LearnerContext& context = {});

}  // namespace sulvio::learning

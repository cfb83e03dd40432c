#include "sulvio/estimator/window_record.hpp"

#include <array>
#include <charconv>
#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <stdexcept>
#include <typeinfo>

#include "sulvio/core/camera.hpp"
#include "sulvio/core/io_error.hpp"
#include "sulvio/factors/imu_factor.hpp"
#include "sulvio/factors/marginalization.hpp"
#include "sulvio/factors/priors.hpp"
#include "sulvio/factors/reprojection.hpp"

namespace sulvio::estimator {
namespace {

// ---------------------------------------------------------------------------------------------
// Writing

class Line {
 public:
  explicit Line(std::string* out) : out_(out) {}
  Line& word(std::string_view w) {
    sep();
    out_->append(w);
    return *this;
  }
  Line& num(double x) {
    sep();
    char buf[32];
    const auto r = std::to_chars(buf, buf + sizeof buf, x);  // shortest form that reads back exactly
    out_->append(buf, r.ptr);
    return *this;
  }
  Line& integer(long long x) {
    sep();
    out_->append(std::to_string(x));
    return *this;
  }
  template <class M>
  Line& nums(const M& m) {  // row-major
    for (Eigen::Index i = 0; i < m.rows(); ++i)
      for (Eigen::Index j = 0; j < m.cols(); ++j) num(m(i, j));
    return *this;
  }
  Line& se3(const SE3& T) {
    double p[7];
    store_se3(T, p);
    for (double x : p) num(x);
    return *this;
  }
  ~Line() { out_->push_back('\n'); }

 private:
  void sep() {
    if (!first_) out_->push_back(' ');
    first_ = false;
  }
  std::string* out_;
  bool first_ = true;
};

}  // namespace

std::string window_record_text(const WindowRecordInfo& info, const solver::Problem& problem, const solver::Values& values) {
  std::string out;
  Line(&out).word("sulvio-window").integer(kWindowRecordVersion);
  Line(&out)
      .word("info")
      .word("keyframe_seq")
      .integer(static_cast<long long>(info.keyframe_seq))
      .word("t_ns")
      .integer(info.t_ns)
      .word("keyframes")
      .integer(info.keyframes)
      .word("max_iterations")
      .integer(info.max_iterations)
      .word("function_tolerance")
      .num(info.function_tolerance);
  if (!info.source.empty()) {
    std::string s = info.source;
    for (char& c : s)
      if (c == '\n' || c == '\r') c = ' ';
    Line(&out).word("source").word(s);
  }

  // Cameras and losses, each written once, by first use.
  std::map<const CameraModel*, int> cameras;
  std::map<const solver::Loss*, int> losses;
  for (const solver::FactorEntry& e : problem.factors()) {
    if (!e.active()) continue;
    if (e.loss && !losses.count(e.loss.get())) {
      const int i = static_cast<int>(losses.size());
      losses[e.loss.get()] = i;
      Line l(&out);
      l.word("loss").integer(i);
      if (const auto* h = dynamic_cast<const solver::HuberLoss*>(e.loss.get())) {
        l.word("huber").num(h->scale());
      } else if (const auto* c = dynamic_cast<const solver::CauchyLoss*>(e.loss.get())) {
        l.word("cauchy").num(c->scale());
      } else if (const auto* t = dynamic_cast<const solver::TukeyLoss*>(e.loss.get())) {
        l.word("tukey").num(t->scale());
      } else {
        throw std::invalid_argument(std::string("window record: no record for loss type ") + typeid(*e.loss).name());
      }
    }
    if (const auto* r = dynamic_cast<const ReprojectionFactor*>(e.factor.get()); r && !cameras.count(r->camera().get())) {
      const auto* pin = dynamic_cast<const PinholeCamera*>(r->camera().get());
      if (!pin) throw std::invalid_argument(std::string("window record: no record for camera type ") + typeid(*r->camera()).name());
      const int i = static_cast<int>(cameras.size());
      cameras[pin] = i;
      Line(&out)
          .word("camera")
          .integer(i)
          .word("pinhole")
          .integer(pin->width())
          .integer(pin->height())
          .word(to_string(pin->distortion()))
          .nums(pin->intrinsics().transpose())
          .nums(pin->coefficients().transpose());
    }
  }

  // Variables, renumbered over the live ones.
  std::vector<int> index(static_cast<std::size_t>(values.size()), -1);
  int n = 0;
  for (solver::VarId v = 0; v < values.size(); ++v) {
    if (values.is_removed(v)) continue;
    index[static_cast<std::size_t>(v)] = n;
    Line l(&out);
    l.word("var").integer(n++).word(values.kind(v) == VarKind::kSE3 ? "se3" : "vector");
    l.integer(problem.eliminate(v) ? 1 : 0).integer(values.is_constant(v) ? 1 : 0);
    if (values.kind(v) == VarKind::kVector) l.integer(values.ambient_dim(v));
    const double* x = values.data(v);
    for (int k = 0; k < values.ambient_dim(v); ++k) l.num(x[k]);
  }

  int written = 0;
  for (const solver::FactorEntry& e : problem.factors()) {
    if (!e.active()) continue;
    const Factor* f = e.factor.get();
    Line l(&out);
    // What every factor line starts with; the type's payload follows.
    auto head = [&](const char* type) {
      l.word("factor").word(type).word("loss");
      if (e.loss) {
        l.integer(losses.at(e.loss.get()));
      } else {
        l.word("-");
      }
      l.word("vars").integer(static_cast<long long>(e.vars.size()));
      for (solver::VarId v : e.vars) {
        const int i = v >= 0 && v < values.size() ? index[static_cast<std::size_t>(v)] : -1;
        if (i < 0) throw std::invalid_argument("window record: a factor refers to a removed or unknown variable");
        l.integer(i);
      }
      l.word("sqrt_info").integer(e.sqrt_info.size() == 0 ? 0 : e.sqrt_info.rows()).nums(e.sqrt_info);
    };
    if (const auto* r = dynamic_cast<const ReprojectionFactor*>(f)) {
      head("reprojection");
      l.word("camera").integer(cameras.at(r->camera().get())).word("T_c_b").se3(r->T_c_b()).word("uv").nums(r->uv().transpose());
    } else if (const auto* imu = dynamic_cast<const ImuFactor*>(f)) {
      head("imu");
      const ImuPreintegration& p = imu->preintegration();
      const ImuNoise& q = p.noise();
      l.word("gravity").nums(imu->gravity().transpose()).word("bias").nums(p.bias_gyro().transpose()).nums(p.bias_accel().transpose());
      l.word("noise").num(q.gyro_noise_density).num(q.accel_noise_density).num(q.gyro_random_walk).num(q.accel_random_walk);
      l.word("steps").integer(static_cast<long long>(p.steps().size()));
      for (const ImuPreintegration::Step& s : p.steps()) {
        l.num(s.dt).nums(s.w0.transpose()).nums(s.a0.transpose()).nums(s.w1.transpose()).nums(s.a1.transpose());
      }
    } else if (dynamic_cast<const BiasRandomWalkFactor*>(f)) {
      head("bias_walk");
    } else if (const auto* ps = dynamic_cast<const Se3PriorFactor*>(f)) {
      head("prior_se3");
      l.word("mean").se3(ps->mean());
    } else if (const auto* p3 = dynamic_cast<const VectorPriorFactor<3>*>(f)) {
      head("prior_vector");
      l.word("mean").integer(3).nums(p3->mean().transpose());
    } else if (const auto* p6 = dynamic_cast<const VectorPriorFactor<6>*>(f)) {
      head("prior_vector");
      l.word("mean").integer(6).nums(p6->mean().transpose());
    } else if (const auto* m = dynamic_cast<const MarginalPrior*>(f)) {
      head("marginal");
      l.word("rows").integer(m->residual_dim()).word("x0");
      for (const MarginalizationVariable& v : m->variables())
        for (double x : v.x0) l.num(x);
      l.word("r0").nums(m->r0().transpose()).word("J").nums(m->jacobian());
    } else {
      throw std::invalid_argument(std::string("window record: no record for factor type ") + typeid(*f).name());
    }
    ++written;
  }
  Line(&out).word("end").word("factors").integer(written);
  return out;
}

// ---------------------------------------------------------------------------------------------
// Reading

namespace {

/// The tokens of one line, read front to back; every failure names the file and line.
class Tokens {
 public:
  Tokens(std::string_view line, const std::filesystem::path& name, std::size_t line_no) : name_(name), line_(line_no) {
    std::size_t i = 0;
    while (i < line.size()) {
      while (i < line.size() && (line[i] == ' ' || line[i] == '\t' || line[i] == '\r')) ++i;
      std::size_t j = i;
      while (j < line.size() && line[j] != ' ' && line[j] != '\t' && line[j] != '\r') ++j;
      if (j > i) t_.push_back(line.substr(i, j - i));
      i = j;
    }
  }
  bool empty() const { return t_.empty(); }
  bool done() const { return k_ >= t_.size(); }
  std::string_view peek() const { return done() ? std::string_view() : t_[k_]; }
  [[noreturn]] void fail(const std::string& why) const { throw IoError(name_, line_, why); }
  std::string_view word() {
    if (done()) fail("line ends early");
    return t_[k_++];
  }
  void expect(std::string_view w) {
    const std::string_view got = word();
    if (got != w) fail("expected '" + std::string(w) + "', found '" + std::string(got) + "'");
  }
  long long integer(long long lo, long long hi, const char* what) {
    const std::string_view w = word();
    long long x = 0;
    const auto r = std::from_chars(w.data(), w.data() + w.size(), x);
    if (r.ec != std::errc() || r.ptr != w.data() + w.size()) fail(std::string("not an integer for ") + what + ": '" + std::string(w) + "'");
    if (x < lo || x > hi) fail(std::string(what) + " " + std::to_string(x) + " out of range [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
    return x;
  }
  double num(const char* what) {
    const std::string_view w = word();
    double x = 0.0;
    const auto r = std::from_chars(w.data(), w.data() + w.size(), x);
    if (r.ec != std::errc() || r.ptr != w.data() + w.size()) fail(std::string("not a number for ") + what + ": '" + std::string(w) + "'");
    if (!std::isfinite(x)) fail(std::string("non-finite ") + what);
    return x;
  }
  template <int R, int C = 1>
  Eigen::Matrix<double, R, C> fixed(const char* what) {
    Eigen::Matrix<double, R, C> m;
    for (int i = 0; i < R; ++i)
      for (int j = 0; j < C; ++j) m(i, j) = num(what);
    return m;
  }
  Eigen::MatrixXd matrix(long long rows, long long cols, const char* what) {
    if (rows * cols > static_cast<long long>(t_.size() - k_)) fail(std::string("line ends early in ") + what);
    Eigen::MatrixXd m(rows, cols);
    for (Eigen::Index i = 0; i < m.rows(); ++i)
      for (Eigen::Index j = 0; j < m.cols(); ++j) m(i, j) = num(what);
    return m;
  }
  /// An SE3 as [qx qy qz qw tx ty tz] with a unit quaternion (within 1e-6).
  std::array<double, 7> se3(const char* what) {
    std::array<double, 7> p{};
    for (double& x : p) x = num(what);
    const double n = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2] + p[3] * p[3]);
    if (std::abs(n - 1.0) > 1e-6) fail(std::string(what) + ": quaternion of norm " + std::to_string(n) + ", not a rotation");
    return p;
  }
  void finish() {
    if (!done()) fail("unexpected '" + std::string(peek()) + "' at the end of the line");
  }

 private:
  std::vector<std::string_view> t_;
  std::size_t k_ = 0;
  const std::filesystem::path& name_;
  std::size_t line_;
};

struct VarSpec {
  VarKind kind;
  int ambient;
};

}  // namespace

RecordedWindow parse_window_record(std::string_view text, const std::filesystem::path& name) {
  RecordedWindow w;
  std::vector<std::shared_ptr<const CameraModel>> cameras;
  std::vector<std::shared_ptr<const solver::Loss>> losses;
  std::vector<VarSpec> vars;
  std::vector<double> raw;
  bool header = false, ended = false;
  int factors = 0;
  std::size_t line_no = 0, pos = 0;
  constexpr long long kMaxCount = 1 << 24;

  while (pos < text.size()) {
    std::size_t eol = text.find('\n', pos);
    if (eol == std::string_view::npos) eol = text.size();
    const std::string_view line = text.substr(pos, eol - pos);
    pos = eol + 1;
    ++line_no;
    Tokens t(line, name, line_no);
    if (t.empty() || t.peek().front() == '#') continue;
    if (ended) t.fail("text after the 'end' line");
    const std::string_view kind = t.word();
    if (!header) {
      if (kind != "sulvio-window") t.fail("not a recorded window (the first line must be 'sulvio-window " + std::to_string(kWindowRecordVersion) + "')");
      const long long v = t.integer(0, 1 << 30, "version");
      if (v != kWindowRecordVersion)
        t.fail("format version " + std::to_string(v) + "; this build reads version " + std::to_string(kWindowRecordVersion));
      t.finish();
      header = true;
      continue;
    }
    if (kind == "info") {
      t.expect("keyframe_seq");
      w.info.keyframe_seq = static_cast<std::uint64_t>(t.integer(0, std::numeric_limits<long long>::max(), "keyframe_seq"));
      t.expect("t_ns");
      w.info.t_ns = t.integer(std::numeric_limits<long long>::min(), std::numeric_limits<long long>::max(), "t_ns");
      t.expect("keyframes");
      w.info.keyframes = static_cast<int>(t.integer(0, kMaxCount, "keyframes"));
      t.expect("max_iterations");
      w.info.max_iterations = static_cast<int>(t.integer(0, kMaxCount, "max_iterations"));
      t.expect("function_tolerance");
      w.info.function_tolerance = t.num("function_tolerance");
      t.finish();
    } else if (kind == "source") {
      const std::size_t at = line.find("source") + 6;
      w.info.source = std::string(line.substr(std::min(line.size(), at + 1)));
    } else if (kind == "camera") {
      if (t.integer(0, kMaxCount, "camera index") != static_cast<long long>(cameras.size())) t.fail("cameras must be numbered 0, 1, ... in order");
      t.expect("pinhole");
      const int wd = static_cast<int>(t.integer(1, 1 << 20, "image width"));
      const int ht = static_cast<int>(t.integer(1, 1 << 20, "image height"));
      const std::string_view d = t.word();
      DistortionModel m;
      if (d == "none") {
        m = DistortionModel::kNone;
      } else if (d == "radtan") {
        m = DistortionModel::kRadTan;
      } else if (d == "equidistant") {
        m = DistortionModel::kEquidistant;
      } else {
        t.fail("unknown distortion model '" + std::string(d) + "' (none, radtan, equidistant)");
      }
      const Vec4 k = t.fixed<4>("intrinsics");
      const Vec4 c = t.fixed<4>("distortion coefficients");
      if (!(k[0] > 0.0 && k[1] > 0.0)) t.fail("focal lengths must be positive");
      t.finish();
      cameras.push_back(std::make_shared<PinholeCamera>(wd, ht, k, m, c));
    } else if (kind == "loss") {
      if (t.integer(0, kMaxCount, "loss index") != static_cast<long long>(losses.size())) t.fail("losses must be numbered 0, 1, ... in order");
      const std::string_view type = t.word();
      const double a = t.num("loss scale");
      if (!(a >= 1e-6 && a <= 1e6)) t.fail("loss scale must be in [1e-6, 1e6]");
      t.finish();
      if (type == "huber") {
        losses.push_back(std::make_shared<solver::HuberLoss>(a));
      } else if (type == "cauchy") {
        losses.push_back(std::make_shared<solver::CauchyLoss>(a));
      } else if (type == "tukey") {
        losses.push_back(std::make_shared<solver::TukeyLoss>(a));
      } else {
        t.fail("unknown loss '" + std::string(type) + "' (huber, cauchy, tukey)");
      }
    } else if (kind == "var") {
      if (factors > 0) t.fail("variables must come before the factors");
      if (t.integer(0, kMaxCount, "variable index") != static_cast<long long>(vars.size())) t.fail("variables must be numbered 0, 1, ... in order");
      const std::string_view type = t.word();
      const bool elim = t.integer(0, 1, "eliminate flag") != 0;
      const bool constant = t.integer(0, 1, "constant flag") != 0;
      solver::VarId id;
      if (type == "se3") {
        const std::array<double, 7> p = t.se3("SE3 variable");
        id = w.values.add_se3(load_se3(p.data()));
        raw.insert(raw.end(), p.begin(), p.end());
        vars.push_back({VarKind::kSE3, 7});
      } else if (type == "vector") {
        const int n = static_cast<int>(t.integer(1, 1024, "vector size"));
        if (elim && n > 16) t.fail("an eliminated variable has at most 16 entries (the solver's Schur kernels), this one " + std::to_string(n));
        const Eigen::MatrixXd x = t.matrix(n, 1, "vector variable");
        id = w.values.add_vector(x.data(), n);
        raw.insert(raw.end(), x.data(), x.data() + n);
        vars.push_back({VarKind::kVector, n});
      } else {
        t.fail("unknown variable type '" + std::string(type) + "' (se3, vector)");
      }
      t.finish();
      if (elim) {
        w.problem.set_eliminate(id);
        ++w.landmarks;
      }
      if (constant) w.values.set_constant(id);
    } else if (kind == "factor") {
      const std::string_view type = t.word();
      t.expect("loss");
      std::shared_ptr<const solver::Loss> loss;
      if (t.peek() == "-") {
        t.word();
      } else {
        const long long li = t.integer(0, kMaxCount, "loss index");
        if (li >= static_cast<long long>(losses.size())) t.fail("loss " + std::to_string(li) + " is not defined above");
        loss = losses[static_cast<std::size_t>(li)];
      }
      t.expect("vars");
      const long long nv = t.integer(1, 128, "variable count");
      std::vector<solver::VarId> fv;
      for (long long i = 0; i < nv; ++i) {
        const long long v = t.integer(0, kMaxCount, "variable");
        if (v >= static_cast<long long>(vars.size())) t.fail("variable " + std::to_string(v) + " is not defined above");
        for (solver::VarId u : fv)
          if (u == v) t.fail("variable " + std::to_string(v) + " appears twice in one factor");
        fv.push_back(static_cast<solver::VarId>(v));
      }
      t.expect("sqrt_info");
      const long long d = t.integer(0, 4096, "sqrt_info size");
      const Eigen::MatrixXd L = t.matrix(d, d, "sqrt_info");
      auto need = [&](std::initializer_list<VarSpec> spec) {
        if (fv.size() != spec.size()) t.fail(std::string(type) + " factor takes " + std::to_string(spec.size()) + " variables");
        std::size_t i = 0;
        for (const VarSpec& s : spec) {
          const VarSpec& got = vars[static_cast<std::size_t>(fv[i])];
          if (got.kind != s.kind || got.ambient != s.ambient)
            t.fail(std::string(type) + " factor: variable " + std::to_string(fv[i]) + " (argument " + std::to_string(i + 1) + ") is of the wrong kind or size");
          ++i;
        }
      };
      const VarSpec kPose{VarKind::kSE3, 7}, kVec3{VarKind::kVector, 3}, kVec6{VarKind::kVector, 6};
      std::shared_ptr<const Factor> f;
      if (type == "reprojection") {
        need({kPose, kVec3});
        t.expect("camera");
        const long long c = t.integer(0, kMaxCount, "camera");
        if (c >= static_cast<long long>(cameras.size())) t.fail("camera " + std::to_string(c) + " is not defined above");
        t.expect("T_c_b");
        const std::array<double, 7> T = t.se3("T_c_b");
        t.expect("uv");
        const Vec2 uv = t.fixed<2>("uv");
        f = std::make_shared<ReprojectionFactor>(cameras[static_cast<std::size_t>(c)], load_se3(T.data()).inverse(), uv);
        ++w.observations;
      } else if (type == "imu") {
        need({kPose, kVec3, kVec6, kPose, kVec3});
        t.expect("gravity");
        const Vec3 g = t.fixed<3>("gravity");
        t.expect("bias");
        const Vec3 bg = t.fixed<3>("gyro bias"), ba = t.fixed<3>("accel bias");
        t.expect("noise");
        ImuNoise q;
        q.gyro_noise_density = t.num("noise");
        q.accel_noise_density = t.num("noise");
        q.gyro_random_walk = t.num("noise");
        q.accel_random_walk = t.num("noise");
        if (q.gyro_noise_density < 0.0 || q.accel_noise_density < 0.0 || q.gyro_random_walk < 0.0 || q.accel_random_walk < 0.0)
          t.fail("negative IMU noise density");
        t.expect("steps");
        const long long ns = t.integer(1, 1 << 20, "IMU step count");
        auto pre = std::make_shared<ImuPreintegration>(bg, ba, q);
        for (long long s = 0; s < ns; ++s) {
          const double dt = t.num("IMU step duration");
          const Vec3 w0 = t.fixed<3>("gyro sample"), a0 = t.fixed<3>("accel sample"), w1 = t.fixed<3>("gyro sample"),
                     a1 = t.fixed<3>("accel sample");
          // Beyond these no IMU measures; refusing them keeps the integration finite.
          if (!(dt > 0.0 && dt <= 10.0)) t.fail("IMU step duration " + std::to_string(dt) + " s outside (0, 10]");
          if (w0.cwiseAbs().maxCoeff() > 1e3 || w1.cwiseAbs().maxCoeff() > 1e3 || a0.cwiseAbs().maxCoeff() > 1e4 ||
              a1.cwiseAbs().maxCoeff() > 1e4 || bg.cwiseAbs().maxCoeff() > 1e3 || ba.cwiseAbs().maxCoeff() > 1e4)
            t.fail("IMU sample or bias beyond 1e3 rad/s or 1e4 m/s^2");
          pre->integrate(dt, w0, a0, w1, a1);
        }
        f = std::make_shared<ImuFactor>(pre, g);
      } else if (type == "bias_walk") {
        need({kVec6, kVec6});
        f = std::make_shared<BiasRandomWalkFactor>();
      } else if (type == "prior_se3") {
        need({kPose});
        t.expect("mean");
        const std::array<double, 7> T = t.se3("prior mean");
        f = std::make_shared<Se3PriorFactor>(load_se3(T.data()));
      } else if (type == "prior_vector") {
        t.expect("mean");
        const long long n = t.integer(3, 6, "prior size");
        if (n == 3) {
          need({kVec3});
          f = std::make_shared<VectorPriorFactor<3>>(t.fixed<3>("prior mean"));
        } else if (n == 6) {
          need({kVec6});
          f = std::make_shared<VectorPriorFactor<6>>(t.fixed<6>("prior mean"));
        } else {
          t.fail("vector priors are of size 3 or 6");
        }
      } else if (type == "marginal") {
        t.expect("rows");
        const long long rows = t.integer(1, 4096, "marginal prior rows");
        t.expect("x0");
        std::vector<MarginalizationVariable> mv;
        long long cols = 0;
        for (solver::VarId v : fv) {
          const VarSpec& s = vars[static_cast<std::size_t>(v)];
          MarginalizationVariable m;
          m.kind = s.kind;
          if (s.kind == VarKind::kSE3) {
            const std::array<double, 7> T = t.se3("marginal prior x0");
            m.x0.assign(T.begin(), T.end());
          } else {
            const Eigen::MatrixXd x = t.matrix(s.ambient, 1, "marginal prior x0");
            m.x0.assign(x.data(), x.data() + s.ambient);
          }
          cols += m.tangent_dim();
          mv.push_back(std::move(m));
        }
        t.expect("r0");
        const Eigen::MatrixXd r0 = t.matrix(rows, 1, "marginal prior r0");
        t.expect("J");
        const Eigen::MatrixXd J = t.matrix(rows, cols, "marginal prior J");
        f = std::make_shared<MarginalPrior>(std::move(mv), J, Eigen::VectorXd(r0));
      } else {
        t.fail("unknown factor type '" + std::string(type) + "'");
      }
      t.finish();
      if (d != 0 && d != f->residual_dim())
        t.fail("sqrt_info is " + std::to_string(d) + "x" + std::to_string(d) + ", the factor has " + std::to_string(f->residual_dim()) + " residuals");
      w.problem.add_factor(std::move(f), std::move(fv), L, std::move(loss));
      ++factors;
    } else if (kind == "end") {
      t.expect("factors");
      const long long n = t.integer(0, std::numeric_limits<long long>::max(), "factor count");
      if (n != factors) t.fail("the file ends after " + std::to_string(factors) + " factors, it says " + std::to_string(n));
      t.finish();
      ended = true;
    } else {
      t.fail("unknown record '" + std::string(kind) + "'");
    }
  }
  if (!header) throw IoError(name, "empty: not a recorded window");
  if (!ended) throw IoError(name, line_no, "no 'end' line: the file is truncated");
  w.values.set_raw(raw);  // the recorded bits, not a re-normalized quaternion
  return w;
}

RecordedWindow read_window_record(const std::filesystem::path& file) {
  std::ifstream f(file, std::ios::binary);
  if (!f) throw IoError(file, "cannot open");
  std::ostringstream s;
  s << f.rdbuf();
  if (f.bad()) throw IoError(file, "read failed");
  return parse_window_record(s.str(), file);
}

}  // namespace sulvio::estimator

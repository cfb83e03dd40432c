#include "sulvio/config.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <sstream>
#include <vector>

#include "sulvio/core/io_error.hpp"

namespace sulvio::tools {
namespace {

using estimator::EstimatorOptions;

struct Field {
  std::string key;  ///< full dotted name
  std::function<void(EstimatorOptions&, const YAML::Node&)> set;  ///< throws std::invalid_argument
  std::function<std::string(const EstimatorOptions&)> get;
};

/// The shortest decimal text that reads back as the same double.
std::string shortest(double v) {
  char buf[40];
  for (int p = 6; p <= 17; ++p) {
    std::snprintf(buf, sizeof buf, "%.*g", p, v);
    if (std::strtod(buf, nullptr) == v) break;
  }
  std::string s = buf;
  // A YAML reader must see a float, not an int, where the field is a double.
  if (s.find_first_of(".eEn") == std::string::npos) s += ".0";
  return s;
}

template <typename T>
Field field(const char* key, T& (*acc)(EstimatorOptions&)) {
  Field f;
  f.key = key;
  f.set = [acc, key](EstimatorOptions& o, const YAML::Node& n) {
    if (!n.IsScalar()) throw std::invalid_argument(std::string("'") + key + "' must be a single value");
    try {
      if constexpr (std::is_same_v<T, bool>) {
        acc(o) = n.as<bool>();
      } else if constexpr (std::is_same_v<T, std::string>) {
        acc(o) = n.as<std::string>();
      } else if constexpr (std::is_floating_point_v<T>) {
        const double v = n.as<double>();
        if (!std::isfinite(v)) throw std::invalid_argument("");
        acc(o) = v;
      } else {
        acc(o) = n.as<T>();
      }
    } catch (const YAML::BadConversion&) {
      const char* what = std::is_same_v<T, bool> ? "true or false" : std::is_floating_point_v<T> ? "a number" : std::is_integral_v<T> ? "an integer" : "a string";
      throw std::invalid_argument(std::string("'") + key + "' must be " + what + ", got '" + n.Scalar() + "'");
    } catch (const std::invalid_argument&) {
      throw std::invalid_argument(std::string("'") + key + "' must be a finite number, got '" + n.Scalar() + "'");
    }
  };
  f.get = [acc](const EstimatorOptions& o) -> std::string {
    const T& v = acc(const_cast<EstimatorOptions&>(o));
    if constexpr (std::is_same_v<T, bool>) return v ? "true" : "false";
    else if constexpr (std::is_same_v<T, std::string>) return v;
    else if constexpr (std::is_floating_point_v<T>) return shortest(v);
    else return std::to_string(v);
  };
  return f;
}

/// An enum field spelled by name.
template <typename E>
Field enum_field(const char* key, E& (*acc)(EstimatorOptions&), std::vector<std::pair<std::string, E>> names) {
  Field f;
  f.key = key;
  f.set = [acc, key, names](EstimatorOptions& o, const YAML::Node& n) {
    const std::string s = n.IsScalar() ? n.Scalar() : "";
    std::string list;
    for (const auto& [name, value] : names) {
      if (name == s) {
        acc(o) = value;
        return;
      }
      list += (list.empty() ? "" : ", ") + name;
    }
    throw std::invalid_argument(std::string("'") + key + "' must be one of " + list + ", got '" + s + "'");
  };
  f.get = [acc, names](const EstimatorOptions& o) -> std::string {
    for (const auto& [name, value] : names)
      if (value == acc(const_cast<EstimatorOptions&>(o))) return name;
    return "?";
  };
  return f;
}

#define SULVIO_FIELD(T, key, member) field<T>(key, +[](EstimatorOptions& o) -> T& { return o.member; })

const std::vector<Field>& fields() {
  using Eq = FrontendOptions::Equalization;
  static const std::vector<Field> f = {
      enum_field<Eq>("frontend.equalization", +[](EstimatorOptions& o) -> Eq& { return o.frontend.equalization; },
                     {{"none", Eq::kNone}, {"histogram", Eq::kHistogram}, {"clahe", Eq::kClahe}}),
      SULVIO_FIELD(double, "frontend.clahe_clip", frontend.clahe_clip),
      SULVIO_FIELD(int, "frontend.target_features", frontend.target_features),
      SULVIO_FIELD(double, "frontend.min_distance_px", frontend.min_distance_px),
      SULVIO_FIELD(int, "frontend.grid_cols", frontend.grid_cols),
      SULVIO_FIELD(int, "frontend.grid_rows", frontend.grid_rows),
      SULVIO_FIELD(double, "frontend.quality_level", frontend.quality_level),
      SULVIO_FIELD(double, "frontend.min_detector_score", frontend.min_detector_score),
      SULVIO_FIELD(double, "frontend.min_corner_ratio", frontend.min_corner_ratio),
      SULVIO_FIELD(int, "frontend.border_px", frontend.border_px),
      SULVIO_FIELD(int, "frontend.detection_candidates", frontend.detection_candidates),
      SULVIO_FIELD(int, "frontend.klt_window", frontend.klt_window),
      SULVIO_FIELD(int, "frontend.pyramid_levels", frontend.pyramid_levels),
      SULVIO_FIELD(int, "frontend.klt_iterations", frontend.klt_iterations),
      SULVIO_FIELD(double, "frontend.klt_epsilon", frontend.klt_epsilon),
      SULVIO_FIELD(int, "frontend.stereo_klt_window", frontend.stereo_klt_window),
      SULVIO_FIELD(int, "frontend.stereo_klt_iterations", frontend.stereo_klt_iterations),
      SULVIO_FIELD(double, "frontend.stereo_klt_epsilon", frontend.stereo_klt_epsilon),
      SULVIO_FIELD(double, "frontend.max_fb_error_px", frontend.max_fb_error_px),
      SULVIO_FIELD(bool, "frontend.temporal_gain_compensation", frontend.temporal_gain_compensation),
      SULVIO_FIELD(double, "frontend.temporal_gain_min_change", frontend.temporal_gain_min_change),
      SULVIO_FIELD(bool, "frontend.reference_refinement", frontend.reference_refinement),
      SULVIO_FIELD(int, "frontend.reference_max_age", frontend.reference_max_age),
      SULVIO_FIELD(double, "frontend.refinement_max_shift_px", frontend.refinement_max_shift_px),
      SULVIO_FIELD(double, "frontend.refinement_max_rms_dn", frontend.refinement_max_rms_dn),
      SULVIO_FIELD(int, "frontend.refinement_radius_px", frontend.refinement_radius_px),
      SULVIO_FIELD(bool, "frontend.drop_on_refinement_failure", frontend.drop_on_refinement_failure),
      SULVIO_FIELD(double, "frontend.stereo_max_epipolar_px", frontend.stereo_max_epipolar_px),
      SULVIO_FIELD(double, "frontend.stereo_min_depth_m", frontend.stereo_min_depth_m),
      SULVIO_FIELD(double, "frontend.stereo_max_depth_m", frontend.stereo_max_depth_m),
      SULVIO_FIELD(double, "frontend.stereo_default_depth_m", frontend.stereo_default_depth_m),
      SULVIO_FIELD(double, "frontend.stereo_guess_radius_px", frontend.stereo_guess_radius_px),
      SULVIO_FIELD(int, "frontend.stereo_highpass_px", frontend.stereo_highpass_px),
      SULVIO_FIELD(int, "frontend.stereo_guess_min_neighbours", frontend.stereo_guess_min_neighbours),
      SULVIO_FIELD(double, "frontend.stereo_max_lr_error_px", frontend.stereo_max_lr_error_px),
      SULVIO_FIELD(bool, "frontend.stereo_gain_compensation", frontend.stereo_gain_compensation),
      enum_field<RansacModel>("frontend.ransac", +[](EstimatorOptions& o) -> RansacModel& { return o.frontend.ransac; },
                              {{"auto", RansacModel::kAuto}, {"2pt", RansacModel::kTwoPointGyro}, {"5pt", RansacModel::kEssential5pt},
                               {"none", RansacModel::kNone}}),
      SULVIO_FIELD(double, "frontend.ransac_threshold_px", frontend.ransac_threshold_px),
      SULVIO_FIELD(double, "frontend.ransac_confidence", frontend.ransac_confidence),
      SULVIO_FIELD(int, "frontend.ransac_max_iterations", frontend.ransac_max_iterations),
      SULVIO_FIELD(std::uint64_t, "frontend.ransac_seed", frontend.ransac_seed),

      SULVIO_FIELD(double, "imu.gravity_m_s2", imu.gravity_m_s2),
      SULVIO_FIELD(double, "imu.noise_scale", imu.noise_scale),
      SULVIO_FIELD(double, "imu.walk_scale", imu.walk_scale),
      SULVIO_FIELD(double, "imu.warn_gap_s", imu.warn_gap_s),
      SULVIO_FIELD(double, "imu.max_gap_s", imu.max_gap_s),

      SULVIO_FIELD(double, "init.window_s", init.window_s),
      SULVIO_FIELD(double, "init.static_max_accel_std_m_s2", init.static_max_accel_std_m_s2),
      SULVIO_FIELD(double, "init.static_max_gyro_std_rad_s", init.static_max_gyro_std_rad_s),
      SULVIO_FIELD(double, "init.static_max_motion_px", init.static_max_motion_px),
      SULVIO_FIELD(double, "init.align_keyframe_dt_s", init.align_keyframe_dt_s),
      SULVIO_FIELD(double, "init.align_gravity_tolerance", init.align_gravity_tolerance),
      SULVIO_FIELD(double, "init.align_max_residual_m", init.align_max_residual_m),
      SULVIO_FIELD(double, "init.prior_position_sigma_m", init.prior_position_sigma_m),
      SULVIO_FIELD(double, "init.prior_yaw_sigma_rad", init.prior_yaw_sigma_rad),
      SULVIO_FIELD(double, "init.prior_roll_pitch_sigma_rad", init.prior_roll_pitch_sigma_rad),
      SULVIO_FIELD(double, "init.prior_gyro_bias_sigma_rad_s", init.prior_gyro_bias_sigma_rad_s),
      SULVIO_FIELD(double, "init.prior_accel_bias_sigma_m_s2", init.prior_accel_bias_sigma_m_s2),
      SULVIO_FIELD(int, "init.min_stereo_landmarks", init.min_stereo_landmarks),
      SULVIO_FIELD(double, "init.prior_velocity_rest_sigma_m_s", init.prior_velocity_rest_sigma_m_s),
      SULVIO_FIELD(double, "init.prior_velocity_moving_sigma_m_s", init.prior_velocity_moving_sigma_m_s),

      SULVIO_FIELD(double, "keyframe.min_interval_s", keyframe.min_interval_s),
      SULVIO_FIELD(double, "keyframe.max_interval_s", keyframe.max_interval_s),
      SULVIO_FIELD(double, "keyframe.min_parallax_px", keyframe.min_parallax_px),
      SULVIO_FIELD(double, "keyframe.still_parallax_px", keyframe.still_parallax_px),
      SULVIO_FIELD(double, "keyframe.still_max_interval_s", keyframe.still_max_interval_s),
      SULVIO_FIELD(double, "keyframe.min_tracked_ratio", keyframe.min_tracked_ratio),
      SULVIO_FIELD(int, "keyframe.min_tracked", keyframe.min_tracked),

      SULVIO_FIELD(double, "tracking.huber_px", tracking.huber_px),
      SULVIO_FIELD(double, "tracking.chi2_threshold", tracking.chi2_threshold),
      SULVIO_FIELD(int, "tracking.max_iterations", tracking.max_iterations),
      SULVIO_FIELD(int, "tracking.min_inliers", tracking.min_inliers),
      SULVIO_FIELD(int, "tracking.lost_frames_to_reset", tracking.lost_frames_to_reset),
      SULVIO_FIELD(int, "tracking.lost_keyframe_min_stereo", tracking.lost_keyframe_min_stereo),
      SULVIO_FIELD(double, "tracking.ransac_threshold_px", tracking.ransac_threshold_px),
      SULVIO_FIELD(double, "tracking.reference_horizon_s", tracking.reference_horizon_s),

      SULVIO_FIELD(int, "mapping.window_keyframes", mapping.window_keyframes),
      SULVIO_FIELD(int, "mapping.max_iterations", mapping.max_iterations),
      SULVIO_FIELD(int, "mapping.refine_iterations", mapping.refine_iterations),
      SULVIO_FIELD(double, "mapping.function_tolerance", mapping.function_tolerance),
      SULVIO_FIELD(double, "mapping.huber_px", mapping.huber_px),
      SULVIO_FIELD(double, "mapping.chi2_threshold", mapping.chi2_threshold),
      SULVIO_FIELD(double, "mapping.min_depth_m", mapping.min_depth_m),
      SULVIO_FIELD(double, "mapping.max_depth_m", mapping.max_depth_m),
      SULVIO_FIELD(double, "mapping.stereo_max_error_px", mapping.stereo_max_error_px),
      SULVIO_FIELD(double, "mapping.min_parallax_deg", mapping.min_parallax_deg),
      SULVIO_FIELD(bool, "mapping.marginalize_ended_tracks", mapping.marginalize_ended_tracks),
      SULVIO_FIELD(int, "mapping.solver_threads", mapping.solver_threads),
      SULVIO_FIELD(bool, "mapping.window_covariance", mapping.window_covariance),
      SULVIO_FIELD(double, "mapping.divergence_speed_m_s", mapping.divergence_speed_m_s),
      SULVIO_FIELD(double, "mapping.divergence_accel_bias_m_s2", mapping.divergence_accel_bias_m_s2),
      SULVIO_FIELD(double, "mapping.divergence_gyro_bias_rad_s", mapping.divergence_gyro_bias_rad_s),

      SULVIO_FIELD(std::string, "learner.name", learner.name),
      SULVIO_FIELD(bool, "deterministic", deterministic),
  };
  return f;
}
#undef SULVIO_FIELD

const Field* find_field(const std::string& key) {
  for (const Field& f : fields())
    if (f.key == key) return &f;
  return nullptr;
}

bool is_section(const std::string& path) {
  for (const Field& f : fields())
    if (f.key.rfind(path + ".", 0) == 0) return true;
  return path == "learner";
}

void walk(const YAML::Node& node, const std::string& prefix, EstimatorOptions& o, const std::filesystem::path& file) {
  for (auto it = node.begin(); it != node.end(); ++it) {
    const std::size_t line = static_cast<std::size_t>(it->first.Mark().line + 1);
    const std::string key = it->first.as<std::string>();
    const std::string path = prefix.empty() ? key : prefix + "." + key;
    const YAML::Node value = it->second;  // a copy: the iterator's pair is a temporary
    if (path == "learner.options") {
      if (value.IsNull()) continue;
      if (!value.IsMap()) throw IoError(file, line, "'learner.options' must be a map of option names to values");
      for (auto jt = value.begin(); jt != value.end(); ++jt) {
        if (!jt->second.IsScalar())
          throw IoError(file, static_cast<std::size_t>(jt->first.Mark().line + 1), "learner option '" + jt->first.as<std::string>() + "' must be a single value");
        o.learner.options[jt->first.as<std::string>()] = jt->second.Scalar();
      }
      continue;
    }
    if (value.IsMap()) {
      if (!is_section(path)) throw IoError(file, line, "unknown section '" + path + "'");
      walk(value, path, o, file);
      continue;
    }
    const Field* f = find_field(path);
    if (!f) {
      if (is_section(path)) throw IoError(file, line, "'" + path + "' is a section and needs keys under it");
      throw IoError(file, line, "unknown key '" + path + "'");
    }
    try {
      f->set(o, value);
    } catch (const std::invalid_argument& e) {
      throw IoError(file, line, e.what());
    }
  }
}

}  // namespace

estimator::EstimatorOptions parse_config(const std::string& text, const std::filesystem::path& name) {
  EstimatorOptions o;
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw IoError(name, static_cast<std::size_t>(e.mark.line + 1), std::string("not valid YAML: ") + e.msg);
  }
  if (root.IsNull()) return o;
  if (!root.IsMap()) throw IoError(name, "the config must be a map of sections");
  walk(root, "", o, name);
  std::string why;
  if (!o.is_valid(&why)) throw IoError(name, "invalid value: " + why);
  return o;
}

estimator::EstimatorOptions load_config(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw IoError(path, "cannot open the config file");
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_config(ss.str(), path);
}

std::string config_to_yaml(const estimator::EstimatorOptions& o, const std::map<std::string, std::string>* learner_options) {
  std::string out = "# sulvio estimator config: every key (tools/sulvio/config.cpp; docs/estimator.md)\n";
  std::string section;
  for (const Field& f : fields()) {
    const std::size_t dot = f.key.find('.');
    const std::string sec = dot == std::string::npos ? "" : f.key.substr(0, dot);
    const std::string key = dot == std::string::npos ? f.key : f.key.substr(dot + 1);
    if (sec != section) {
      section = sec;
      if (!sec.empty()) out += sec + ":\n";
    }
    out += (sec.empty() ? "" : "  ") + key + ": " + f.get(o) + "\n";
    if (f.key == "learner.name") {
      const auto& opts = learner_options ? *learner_options : o.learner.options;
      if (opts.empty()) {
        out += "  options: {}\n";
      } else {
        out += "  options:\n";
        for (const auto& [k, v] : opts) out += "    " + k + ": " + v + "\n";
      }
    }
  }
  return out;
}

}  // namespace sulvio::tools

// EuRoC ASL sensor.yaml and Kalibr camchain loaders (yaml-cpp stays private to core).
#include <yaml-cpp/yaml.h>

#include <fstream>
#include <sstream>

#include "sulvio/core/calibration.hpp"
#include "sulvio/core/io_error.hpp"

namespace sulvio {
namespace {

namespace fs = std::filesystem;

/// Parse a yaml file; OpenCV's "%YAML:1.0" first line (Kimera's copies have it) is not valid YAML 1.2
/// for yaml-cpp, so it is blanked (keeping the line numbers).
YAML::Node load_yaml(const fs::path& path) {
  if (!fs::exists(path)) throw IoError(path, "file not found");
  std::ifstream in(path);
  if (!in) throw IoError(path, "cannot open file");
  std::stringstream ss;
  ss << in.rdbuf();
  std::string text = ss.str();
  if (text.rfind("%YAML:", 0) == 0) text.replace(0, text.find('\n'), "");
  try {
    return YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw IoError(path, static_cast<std::size_t>(e.mark.line + 1), "invalid YAML: " + e.msg);
  }
}

YAML::Node require(const YAML::Node& node, const std::string& key, const fs::path& path) {
  const YAML::Node child = node[key];
  if (!child) {
    throw IoError(path, node.Mark().line >= 0 ? static_cast<std::size_t>(node.Mark().line + 1) : 0,
                  "missing key '" + key + "'");
  }
  return child;
}

template <typename T>
T as(const YAML::Node& node, const std::string& what, const fs::path& path) {
  try {
    return node.as<T>();
  } catch (const YAML::Exception&) {
    throw IoError(path, static_cast<std::size_t>(node.Mark().line + 1), "malformed value for '" + what + "'");
  }
}

std::vector<double> numbers(const YAML::Node& node, const std::string& what, std::size_t n, const fs::path& path) {
  const auto v = as<std::vector<double>>(node, what, path);
  if (v.size() != n) {
    throw IoError(path, static_cast<std::size_t>(node.Mark().line + 1),
                  "'" + what + "' has " + std::to_string(v.size()) + " values, expected " + std::to_string(n));
  }
  for (double x : v) {
    if (!std::isfinite(x)) throw IoError(path, static_cast<std::size_t>(node.Mark().line + 1), "'" + what + "' is not finite");
  }
  return v;
}

/// A 4x4 rigid transform, either EuRoC style {rows, cols, data: [16]} or Kalibr style [[4] x 4].
SE3 read_transform(const YAML::Node& node, const std::string& what, const fs::path& path) {
  Mat4 T;
  if (node.IsMap()) {
    const auto d = numbers(require(node, "data", path), what + ".data", 16, path);
    for (int i = 0; i < 16; ++i) T(i / 4, i % 4) = d[static_cast<std::size_t>(i)];
  } else if (node.IsSequence() && node.size() == 4) {
    for (int r = 0; r < 4; ++r) {
      const auto row = numbers(node[static_cast<std::size_t>(r)], what, 4, path);
      for (int c = 0; c < 4; ++c) T(r, c) = row[static_cast<std::size_t>(c)];
    }
  } else {
    throw IoError(path, static_cast<std::size_t>(node.Mark().line + 1), "'" + what + "' is not a 4x4 matrix");
  }
  const Mat3 R = T.topLeftCorner<3, 3>();
  if ((R.transpose() * R - Mat3::Identity()).norm() > 1e-5 || std::abs(R.determinant() - 1.0) > 1e-5) {
    throw IoError(path, static_cast<std::size_t>(node.Mark().line + 1), "'" + what + "' is not a rigid transform");
  }
  return SE3::from_matrix(T);
}

DistortionModel parse_distortion(const std::string& s, const YAML::Node& node, const fs::path& path) {
  if (s == "radial-tangential" || s == "radtan" || s == "plumb_bob") return DistortionModel::kRadTan;
  if (s == "equidistant" || s == "equi" || s == "fisheye") return DistortionModel::kEquidistant;
  if (s == "none") return DistortionModel::kNone;
  throw IoError(path, static_cast<std::size_t>(node.Mark().line + 1), "unsupported distortion model '" + s + "'");
}

std::shared_ptr<const CameraModel> make_camera(const YAML::Node& root, const std::string& intr_key,
                                               const std::string& dist_key, const std::string& coeff_key,
                                               const fs::path& path) {
  const YAML::Node model = require(root, "camera_model", path);
  const auto model_name = as<std::string>(model, "camera_model", path);
  if (model_name != "pinhole") {
    throw IoError(path, static_cast<std::size_t>(model.Mark().line + 1), "unsupported camera_model '" + model_name + "'");
  }
  const auto intr = numbers(require(root, intr_key, path), intr_key, 4, path);
  const YAML::Node dist_node = require(root, dist_key, path);
  const DistortionModel dm = parse_distortion(as<std::string>(dist_node, dist_key, path), dist_node, path);
  const auto coeffs = numbers(require(root, coeff_key, path), coeff_key, 4, path);
  const auto res = numbers(require(root, "resolution", path), "resolution", 2, path);
  if (intr[0] <= 0 || intr[1] <= 0 || res[0] < 1 || res[1] < 1) {
    throw IoError(path, static_cast<std::size_t>(root.Mark().line + 1), "non-positive focal length or resolution");
  }
  return std::make_shared<PinholeCamera>(static_cast<int>(res[0]), static_cast<int>(res[1]),
                                         Vec4(intr[0], intr[1], intr[2], intr[3]), dm,
                                         Vec4(coeffs[0], coeffs[1], coeffs[2], coeffs[3]));
}

double positive(const YAML::Node& root, const std::string& key, const fs::path& path) {
  const YAML::Node n = require(root, key, path);
  const auto v = as<double>(n, key, path);
  if (!(v > 0.0) || !std::isfinite(v)) {
    throw IoError(path, static_cast<std::size_t>(n.Mark().line + 1), "'" + key + "' must be positive and finite");
  }
  return v;
}

}  // namespace

CameraCalibration load_euroc_camera(const fs::path& sensor_yaml, const std::string& name) {
  const YAML::Node root = load_yaml(sensor_yaml);
  CameraCalibration c;
  c.name = name;
  c.T_b_c = read_transform(require(root, "T_BS", sensor_yaml), "T_BS", sensor_yaml);
  c.rate_hz = positive(root, "rate_hz", sensor_yaml);
  c.model = make_camera(root, "intrinsics", "distortion_model", "distortion_coefficients", sensor_yaml);
  return c;
}

ImuCalibration load_euroc_imu(const fs::path& sensor_yaml) {
  const YAML::Node root = load_yaml(sensor_yaml);
  ImuCalibration imu;
  imu.T_b_i = read_transform(require(root, "T_BS", sensor_yaml), "T_BS", sensor_yaml);
  imu.rate_hz = positive(root, "rate_hz", sensor_yaml);
  imu.noise.gyro_noise_density = positive(root, "gyroscope_noise_density", sensor_yaml);
  imu.noise.gyro_random_walk = positive(root, "gyroscope_random_walk", sensor_yaml);
  imu.noise.accel_noise_density = positive(root, "accelerometer_noise_density", sensor_yaml);
  imu.noise.accel_random_walk = positive(root, "accelerometer_random_walk", sensor_yaml);
  return imu;
}

std::vector<CameraCalibration> load_kalibr_camchain(const fs::path& camchain_yaml) {
  const YAML::Node root = load_yaml(camchain_yaml);
  std::vector<CameraCalibration> cams;
  for (int i = 0;; ++i) {
    const std::string name = "cam" + std::to_string(i);
    const YAML::Node cam = root[name];
    if (!cam) break;
    CameraCalibration c;
    c.name = name;
    if (cam["T_imu_cam"]) {
      c.T_b_c = read_transform(cam["T_imu_cam"], name + ".T_imu_cam", camchain_yaml);
    } else {
      c.T_b_c = read_transform(require(cam, "T_cam_imu", camchain_yaml), name + ".T_cam_imu", camchain_yaml).inverse();
    }
    c.model = make_camera(cam, "intrinsics", "distortion_model", "distortion_coeffs", camchain_yaml);
    if (cam["rate_hz"]) c.rate_hz = positive(cam, "rate_hz", camchain_yaml);
    cams.push_back(std::move(c));
  }
  if (cams.empty()) throw IoError(camchain_yaml, "no 'cam0' entry: not a Kalibr camchain");
  return cams;
}

}  // namespace sulvio

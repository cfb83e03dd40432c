#include "sim/simulation.hpp"

#include <yaml-cpp/yaml.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <fstream>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "sim/random.hpp"
#include "sulvio/core/assert.hpp"
#include "sulvio/core/io_error.hpp"
#include "sulvio/core/trajectory_io.hpp"
#include "sulvio/frontend/image_stream.hpp"

namespace sulvio::sim {
namespace fs = std::filesystem;
namespace {

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

// Version 10: a record with any of the euroc preset's keys (auto_exposure, psf_sigma_px, pixel_area,
// vignetting_centre_px, materials, markings, layout, room_encloses_trajectory, calibration_error,
// imu_errors, vehicle_body, jitter, true_rig, true_imu), so that an older reader refuses it rather
// than render other images. Records without them stay version 1, byte for byte. Version 9 is the
// same record before the vehicle body's flicker (the jitter's body_rel, 2026-12-24): read as it is,
// without it (`--if-missing` refuses it, so that a cache of preset euroc is re-rendered). Version 8 has the
// same keys: the preset's cam1 vignetting centre was 30 px right and 7 px up (its record says so,
// and renders it again; `--if-missing` refuses it so that a cache of preset euroc is re-rendered
// with the centre fitted through the high-passed stereo, 2026-12-24). Version 7 is the same
// record before the cameras' vignetting centres (2026-12-24): read as it is, centred. Version 6 is the record before the room around
// the whole trajectory and the floor tape (the markings' marking_tape_share), with the grain's
// mottling twice as strong (2026-12-18): re-rendered, its plain surfaces differ from its images.
// Version 5 has the same keys as 6: the preset's edge step was 0.15
// (its record says so, and renders it again; `--if-missing` refuses it so that a cache of preset
// euroc is re-rendered with the step of 0.05, 2026-12-17). Version 4 is the same record before the
// markings and the preset's own layout (2026-12-17), version 3 before the auto-exposure's steps and
// the brightness jitter, version 2 before pixel_area and the isotropic grain of the plain surfaces:
// all still read, as their truth (poses, geometry, IMU) does not depend on them. Re-rendered, their
// plain surfaces differ from their images (the grain is finer since version 5), and a version 2
// folder's edges too.
constexpr int kFormatVersion = 1, kFormatVersionEurocV2 = 2, kFormatVersionEurocV3 = 3, kFormatVersionEurocV4 = 4, kFormatVersionEurocV5 = 5,
              kFormatVersionEurocV7 = 7, kFormatVersionEurocV8 = 8, kFormatVersionEurocV10 = 10,
              kFormatVersionEuroc = kFormatVersionEurocV10;
constexpr int64_t kMaxGapNs = 100'000'000;     // a longer gap in the input trajectory is an error
constexpr int64_t kEdgeMarginNs = 50'000'000;  // the simulated window keeps this far from the spline's ends

fs::path mav0_of(const fs::path& dir) { return fs::exists(dir / "mav0") ? dir / "mav0" : dir; }

fs::path require_file(const fs::path& p, const std::string& what) {
  std::error_code ec;
  if (!fs::is_regular_file(p, ec)) throw IoError(p, what + " not found");
  return p;
}

std::string read_text(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  if (!in) throw IoError(p, "cannot open");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

void write_text(const fs::path& p, const std::string& text) {
  std::FILE* f = std::fopen(p.c_str(), "wb");
  if (!f) throw IoError(p, "cannot open for writing");
  const bool ok = std::fwrite(text.data(), 1, text.size(), f) == text.size();
  if (std::fclose(f) != 0 || !ok) throw IoError(p, "write failed (disk full?)");
}

std::string fmt17(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

// The spline's control points as text (%.17g round-trips every double exactly).
std::string spline_text(int64_t t0, int64_t dt, const std::vector<Vec3>& p, const std::vector<SO3>& R) {
  std::string s = "# spline control points: t0_ns dt_ns, then px py pz qx qy qz qw per knot\n";
  s += std::to_string(t0) + " " + std::to_string(dt) + "\n";
  for (std::size_t k = 0; k < p.size(); ++k) {
    const Eigen::Quaterniond& q = R[k].quaternion();
    s += fmt17(p[k].x()) + " " + fmt17(p[k].y()) + " " + fmt17(p[k].z()) + " " + fmt17(q.x()) + " " + fmt17(q.y()) + " " + fmt17(q.z()) +
         " " + fmt17(q.w()) + "\n";
  }
  return s;
}

SplineTrajectory parse_spline(const std::string& text, const fs::path& file) {
  std::istringstream in(text);
  std::string line;
  std::size_t line_no = 0;
  int64_t t0 = 0, dt = 0;
  bool header = false;
  std::vector<Vec3> p;
  std::vector<SO3> R;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.empty() || line[0] == '#') continue;
    std::istringstream f(line);
    if (!header) {
      if (!(f >> t0 >> dt) || dt <= 0) throw IoError(file, line_no, "expected 't0_ns dt_ns'");
      header = true;
      continue;
    }
    double v[7];
    for (double& x : v)
      if (!(f >> x) || !std::isfinite(x)) throw IoError(file, line_no, "expected 7 finite numbers 'px py pz qx qy qz qw'");
    p.emplace_back(v[0], v[1], v[2]);
    R.emplace_back(Eigen::Quaterniond(v[6], v[3], v[4], v[5]));
  }
  if (p.size() < 4) throw IoError(file, "fewer than 4 control points");
  return SplineTrajectory(t0, dt, std::move(p), std::move(R));
}

template <typename T>
T get(const YAML::Node& node, const char* key, const fs::path& file) {
  const YAML::Node c = node[key];
  if (!c) throw IoError(file, std::string("missing key '") + key + "'");
  try {
    return c.as<T>();
  } catch (const YAML::Exception&) {
    throw IoError(file, c.Mark().line + 1, std::string("malformed value of '") + key + "'");
  }
}

Vec3 get_vec(const YAML::Node& node, const char* key, const fs::path& file) {
  const YAML::Node c = node[key];
  if (!c || !c.IsSequence() || c.size() != 3) throw IoError(file, std::string("'") + key + "' must be a list of 3 numbers");
  try {
    return Vec3(c[0].as<double>(), c[1].as<double>(), c[2].as<double>());
  } catch (const YAML::Exception&) {
    throw IoError(file, c.Mark().line + 1, std::string("malformed numbers in '") + key + "'");
  }
}

// Scale the four noise densities of an imu0/sensor.yaml, keeping everything else byte for byte.
std::string scale_imu_yaml(const std::string& text, double k, const fs::path& file) {
  if (k == 1.0) return text;
  static const char* keys[] = {"gyroscope_noise_density:", "gyroscope_random_walk:", "accelerometer_noise_density:",
                               "accelerometer_random_walk:"};
  std::istringstream in(text);
  std::string line, out;
  std::size_t line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    const std::size_t first = line.find_first_not_of(" \t");
    for (const char* key : keys) {
      if (first == std::string::npos || line.compare(first, std::string(key).size(), key) != 0) continue;  // keys at the line start only
      const std::size_t v = first + std::string(key).size();
      const std::size_t end = line.find('#', v);
      const std::string value = line.substr(v, end == std::string::npos ? std::string::npos : end - v);
      const std::string rest = end == std::string::npos ? "" : "   " + line.substr(end);
      char* stop = nullptr;
      const double x = std::strtod(value.c_str(), &stop);
      if (stop == value.c_str() || !std::isfinite(x)) throw IoError(file, line_no, std::string("expected a number after '") + key + "'");
      char buf[64];
      std::snprintf(buf, sizeof buf, " %.9g", x * k);
      line = line.substr(0, v) + buf + rest + "  # x" + fmt17(k) + " by the simulator preset";
    }
    out += line + "\n";
  }
  return out;
}

// The record's keys of the euroc preset's option groups, in the order written: one table serves
// write() and load().
using Fields = std::vector<std::pair<const char*, double*>>;
Fields fields(CalibrationErrorOptions& c) {
  return {{"focal_rel", &c.focal_rel},     {"principal_px", &c.principal_px},     {"distortion_rel", &c.distortion_rel}, {"rig_rot_deg", &c.rig_rot_deg},
          {"rig_trans_m", &c.rig_trans_m}, {"stereo_rot_deg", &c.stereo_rot_deg}, {"stereo_trans_m", &c.stereo_trans_m}};
}
Fields fields(ImuErrorOptions& e) {
  return {{"gyro_scale", &e.gyro_scale},
          {"accel_scale", &e.accel_scale},
          {"gyro_misalignment_deg", &e.gyro_misalignment_deg},
          {"accel_misalignment_deg", &e.accel_misalignment_deg},
          {"time_offset_s", &e.time_offset_s},
          {"gyro_instability_rad_s", &e.gyro_instability_rad_s},
          {"accel_instability_m_s2", &e.accel_instability_m_s2},
          {"instability_tau_s", &e.instability_tau_s}};
}
Fields fields(SceneMaterials& m) {
  return {{"region_m", &m.region_m},
          {"plain_share", &m.plain_share},
          {"light_share", &m.light_share},
          {"light_radiance_min", &m.light_radiance_min},
          {"light_radiance_max", &m.light_radiance_max},
          {"plain_contrast_max", &m.plain_contrast_max}};
}
/// The markings' keys (format_version 5), written while marking_share > 0.
Fields marking_fields(SceneMaterials& m) {
  return {{"marking_share", &m.marking_share},
          {"marking_min_m", &m.marking_min_m},
          {"marking_max_m", &m.marking_max_m},
          {"marking_contrast_min", &m.marking_contrast_min},
          {"marking_contrast_max", &m.marking_contrast_max}};
}
Fields fields(SceneGenerationOptions& g) {
  return {{"margin_min_m", &g.margin_min_m},         {"margin_max_m", &g.margin_max_m},   {"min_extent_m", &g.min_extent_m},
          {"min_height_m", &g.min_height_m},         {"floor_m2_per_box", &g.floor_m2_per_box}, {"floor_m2_per_pillar", &g.floor_m2_per_pillar},
          {"wall_m_per_box", &g.wall_m_per_box},     {"clearance_m", &g.clearance_m}};
}
/// Whether a layout differs from the default one (written only then: the other presets keep their bytes).
bool custom_layout(SceneGenerationOptions g) {
  SceneGenerationOptions d;
  const Fields a = fields(g), b = fields(d);
  for (std::size_t k = 0; k < a.size(); ++k)
    if (*a[k].second != *b[k].second) return true;
  return false;
}

}  // namespace

Preset preset(const std::string& name) {
  Preset p;
  p.name = name;
  if (name == "easy") {
    p.photometric.vignetting = 0.15;
    p.photometric.read_noise_dn = 0.8;
    p.photometric.shot_noise_dn = 0.02;
  } else if (name == "medium") {
    p.exposure_s = 0.006;
    p.gain_amplitude = 0.15;
    p.gain_period_s = 10.0;
    p.contrast_scale = 0.8;
    p.photometric.vignetting = 0.3;
    p.photometric.read_noise_dn = 1.5;
    p.photometric.shot_noise_dn = 0.05;
  } else if (name == "hard") {
    p.imu_noise_scale = 2.0;
    p.bias_gyro_rad_s = 0.02;
    p.bias_accel_m_s2 = 0.1;
    p.exposure_s = 0.015;
    p.gain_amplitude = 0.3;
    p.gain_period_s = 6.0;
    p.contrast_scale = 0.6;
    p.photometric.vignetting = 0.45;
    p.photometric.read_noise_dn = 3.0;
    p.photometric.shot_noise_dn = 0.1;
  } else if (name == "euroc") {
    // Measured on, or taken from, the real EuRoC data where it could be (docs/simulator.md, "The
    // euroc preset"); the rest are stated assumptions.
    p.bias_gyro_rad_s = 0.03;   // Basalt's calibrated EuRoC biases: |b_g| 0.08 rad/s, |b_a| 0.16 m/s^2
    p.bias_accel_m_s2 = 0.08;
    p.exposure_s = 0.003;
    p.contrast_scale = 1.3;     // real strong corners (tape, checkerboard) span most of the 8 bits
    // The light's slow drift: the real frames' brightness (mid-tones, steps left out) moves by 0.47%
    // (cam0) and 0.25% (cam1) RMS over 40 frames; 0.02, as until version 6 of the record, rendered
    // 1.57% and 1.58% (the realism table's 8 rooms), and every exposure step was the controller
    // following it; 0.005 renders 0.40% and 0.49%.
    p.gain_amplitude = 0.005;
    p.gain_period_s = 10.0;
    p.materials.region_m = 3.0;
    p.materials.plain_share = 0.85;
    p.materials.light_share = 0.25;
    // Fitted to the real gradient shares (< 1, 4 DN/px): 0.27 with the room 2-3 m away and the grain's
    // weaker mottling (0.21 in the 12 m room until version 6 of the record; 0.2 with the grain once stretched 8:1).
    p.materials.plain_contrast_max = 0.27;
    p.materials.light_radiance_min = 2.5;
    p.materials.light_radiance_max = 5.0;
    // A plain patch carries a marking with probability 0.8 (0.5 until version 6 of the record, in the
    // 12 m room, whose views held 5 times the surface). The detector score's 90th percentile against
    // the real one, 4 rooms: 0.35 with 0.5, 0.68 with 0.8, 0.88 with 1 (whose median is then 1.82 of
    // the real); 0.88 with 0.8 over the realism table's 8 rooms.
    p.materials.marking_share = 0.8;
    p.materials.marking_min_m = 0.05;
    p.materials.marking_max_m = 0.6;
    p.materials.marking_contrast_min = 1.2;
    p.materials.marking_contrast_max = 2.5;
    // The room: around the whole trajectory, its walls 1-1.5 m beyond the path, at least 6 m wide. The
    // real V1_01 frames at rest see their scene at 1.64 / 2.20 / 2.76 m (stereo depth along cam0's axis,
    // 10th percentile / median / 90th; the realism table), the padded mats of a corner 2-3 m away. With
    // the simulated window's path alone (the MAV at rest) and the default margins (1.5-4 m, a room at
    // least 12 m wide) the same span saw 2.23 / 4.23 / 6.12 m (the realism table's 8 rooms); with
    // these, 1.82 / 2.32 / 2.71 m.
    p.room_encloses_trajectory = true;
    p.layout.margin_min_m = 1.0;
    p.layout.margin_max_m = 1.5;
    p.layout.min_extent_m = 6.0;
    // The floor's markings are tape (the real floor's strong corners are on its tapes): the detector
    // score's 90th percentile 0.21 -> 0.36 of the real with the room 2-3 m away and the markings at 0.5.
    p.materials.marking_tape_share = 1.0;
    p.layout.floor_m2_per_box = 12.0;
    p.layout.floor_m2_per_pillar = 50.0;
    p.layout.wall_m_per_box = 12.0;
    p.photometric.psf_sigma_px = 0.8;
    // The pixel's area where one ray aliases (renderer.hpp): edges as the mean of 3 x 3 rays, oblique
    // textures with up to 4 samples along the slope. Reference-alignment losses per frame on 3 s of
    // V1_01, seed 2 (real frames: 0.65): 10.8 with one ray and the grain once stretched 8:1, 7.2 with
    // these alone, 2.9 with the isotropic grain alone, 1.1 with both (2 x 2 rays: 1.2, 4 x 4: 1.05).
    // Over the 4.5 s of the realism table and 4 rooms: 1.1 with 3 x 3 rays, 1.5 with 2 x 2 (27% less
    // ray-casting time).
    p.photometric.edge_samples = 3;
    p.photometric.anisotropic_samples = 4;
    // Which pixels count as edges: a radiance step of 0.05 to a neighbour (white = 1), not the default
    // 0.15, so that the plain surfaces' grain and the markings' weaker edges integrate the pixel's area
    // too. Realism table (73 frames, 4 rooms): reference-alignment losses 2.36 -> 1.93 of the real
    // (0.03: 1.92; 0.005, nearly every pixel: 1.78 at 4 times the rendering time), tracks of 4-7
    // frames +0.068 -> +0.045; 4 s of V1_01 rendered in 12.0 s instead of 9.3.
    p.photometric.edge_radiance_step = 0.05;
    p.photometric.vignetting = 0.28;      // Basalt's EuRoC vignette model: 0.72 at its outermost valid knot
    // cam1's brightness over cam0's at the same point (`sulvio track`'s stereo_brightness_ratio: the
    // log ratio of 7 x 7 patch means at stereo matches, fitted linearly over the image) rises by 0.067
    // per image width from left to right and falls by 0.069 per width from top to bottom in the real
    // V1_01 frames (the realism table's span, the frontend's stereo KLT on high-passed pyramids); two
    // vignettes centred on their principal points give 0.033 and -0.030 (the table's rooms 1-8),
    // cam1's centre 14 px right and 12 px up 0.067 +- 0.005 and -0.067 +- 0.002 (mean and standard
    // error over those rooms): 0.0025 and 0.0031 per px, so 14 +- 2 px right and 12 +- 1 px up. The
    // ratio sees only the difference between the cameras: put on cam1. (Fitted first through the
    // frontend before the high-pass, whose KLT slid to where the brightness matched and so flattened
    // the measured ratio where it was steepest: 30 px right, 7 px up.)
    p.vignetting_centre_px[1][0] = 14.0;
    p.vignetting_centre_px[1][1] = -12.0;
    p.photometric.read_noise_dn = 0.5;    // fitted to the temporal noise of the static real V1_01 frames:
    p.photometric.shot_noise_dn = 0.0115; //   0.85 DN at 40 DN, 1.6 DN at 200 DN
    p.auto_exposure.enabled = true;
    p.auto_exposure.target_dn[0] = 146.0;  // the real frames' means, cam0 and cam1
    p.auto_exposure.target_dn[1] = 131.0;
    // The real frames' exposure steps: 1.4-1.9% of the mid-tones (mean 1.63%), on frames 3 apart
    // (docs/simulator.md). Rendered, a step_rel of 0.015 gave 1.2-1.7% (mean 1.45%), 0.017 gave
    // 1.45-2.04% (1.72%), 0.016 gives 1.47-1.81% (1.59%; the 73 frames of the realism table, 4 rooms).
    p.auto_exposure.update_frames = 3;
    p.auto_exposure.step_rel = 0.016;
    // The controller over-corrects, by 1.5 times the log error: 6 of the real frames' 7 steps are
    // undone at the next update (cam0 -1.9/+1.5%, cam1 +1.5/-1.4% and +1.7/-1.6%), which a damped
    // controller rarely does. tools/realism/exposure_model.py (this controller, the drift and the
    // jitter of format_version 9, 73 frames, 3000 rooms per camera): 0.86 and 0.91 of the steps undone, 3.1 and 5.7
    // steps per 100 frames in cam0 and cam1 (real: 2.8 and 6.9); a rate of 0.6, as until version 6 of
    // the record, gives 0.40 and 0.55 undone, 1.0 and 1.5 steps with this drift.
    p.auto_exposure.rate = 1.5;
    // Their frame-to-frame brightness change (mid-tones, steps left out): std 0.09% in cam0, 0.17%
    // in cam1, correlated 0.56 between the cameras: the light's share 0.066%, cam0's own near none
    // (0.02% here; the renderer's own changes add about 0.03%). Most of cam1's own is not the camera:
    // it is the part of the MAV's body in the bottom right of cam1's image (3.6% of its pixels, whose
    // frame-to-frame changes follow that corner's), which flickers by 2.6% from frame to frame (the
    // motors run; likely the rotors' shadows), while the corner of the body cam0 sees stays within
    // 0.3%. Without those pixels cam1 changes by 0.108% (correlated 0.78 with cam0; the two differ
    // by 0.068%): its own 0.047%. The flicker reaches the auto-exposure's metering: of cam1's 5 steps,
    // the 4 that come after a frame with the body 0.6-1.3 standard deviations off go the way that
    // corrects it. Version 9 of the record put all of it on cam1's whole image (0.1%).
    // docs/simulator.md, the causes' table, "brightness jitter"; docs/benchmarks/realism_V1_01.md.
    p.jitter.light_rel = 0.0006;
    p.jitter.camera_rel[0] = 0.0002;
    p.jitter.camera_rel[1] = 0.00047;
    p.jitter.body_rel[1] = 0.0175;  // fitted to cam1's 0.17%; the body's corner itself: 2.6% from frame to frame, 1.85% in level
    CalibrationErrorOptions& c = p.calibration_error;
    // The stereo part is bounded by the real frames' stereo epipolar error: median 0.168 px, and
    // tracking alone gives 0.162 px (seed 1 without the calibration error), which leaves about
    // 0.05 px to the cameras' relative error. One third of the first draw (principal points 0.1 px,
    // cam1 0.015 deg, focal 0.1%, distortion 1%): the median over 4 rooms 0.274 -> 0.187 px.
    c.focal_rel = 0.0003;
    c.principal_px = 0.03;
    c.distortion_rel = 0.003;
    c.rig_rot_deg = 0.13;       // the IMU-camera part: Basalt's and the official calibration apart
    c.rig_trans_m = 0.0033;
    c.stereo_rot_deg = 0.005;   // 0.04 px at the focal length
    c.stereo_trans_m = 0.00008;
    // The MAV's body below the lenses: fitted to its silhouette in the real V1_01 frames (12 points
    // of the edge in cam0 and cam1, through sensor.yaml's calibration; docs/simulator.md).
    VehicleBody& b = p.vehicle_body;
    b.center_b = Vec3(-0.14301, 0.18131, 0.24524);
    b.semi_u_b = Vec3(-0.08768, 0.19732, 0.17940);
    b.semi_v_b = Vec3(-0.05745, -0.09329, 0.07453);
    b.radiance = 0.6;
    b.rim_radiance = 1.5;
    b.rim_from = 0.96;
    ImuErrorOptions& e = p.imu_errors;
    e.gyro_scale = 0.002;
    e.accel_scale = 0.002;
    e.gyro_misalignment_deg = 0.05;
    e.accel_misalignment_deg = 0.05;
    e.time_offset_s = 0.001;
    e.gyro_instability_rad_s = 1.65e-3;
    e.accel_instability_m_s2 = 0.036;
    e.instability_tau_s = 1.0;
  } else {
    throw std::invalid_argument("unknown preset '" + name + "' (easy, medium, hard, euroc)");
  }
  return p;
}

Simulation Simulation::create(const Trajectory& traj, const fs::path& file, const std::vector<std::size_t>& lines, const fs::path& calib,
                              const SimulationOptions& o) {
  if (traj.size() < 2) throw IoError(file, "the trajectory needs at least 2 poses");
  SULVIO_ASSERT(lines.empty() || lines.size() == traj.size(), "one source line per pose");
  if (!(o.start_s >= 0.0) || !(o.seconds >= 0.0)) throw std::invalid_argument("--start and --seconds must be >= 0");
  auto line_of = [&](std::size_t i) { return lines.empty() ? std::size_t{0} : lines[i]; };

  Simulation s;
  s.preset_ = o.preset;
  s.seed_ = o.seed;
  // Calibration.
  const fs::path mav0 = mav0_of(calib);
  s.inputs_ = {fs::weakly_canonical(mav0), fs::weakly_canonical(file)};
  s.cams_[0] = load_euroc_camera(require_file(mav0 / "cam0" / "sensor.yaml", "calibration"), "cam0");
  s.cams_[1] = load_euroc_camera(require_file(mav0 / "cam1" / "sensor.yaml", "calibration"), "cam1");
  s.imu_ = load_euroc_imu(require_file(mav0 / "imu0" / "sensor.yaml", "calibration"));
  s.read_sensor_files(mav0, false);
  if (!(s.imu_.rate_hz > 0.0) || !(s.cams_[0].rate_hz > 0.0)) throw IoError(mav0, "sensor.yaml rates must be positive");

  // The window, with margins for the spline's support and for the exposure.
  const int64_t first = traj.front().t_ns;
  const double duration_s = 1e-9 * static_cast<double>(traj.back().t_ns - first);
  if (o.start_s >= duration_s)  // before converting to ns: no overflow for huge values
    throw IoError(file, "--start " + std::to_string(o.start_s) + " s is past the end of the trajectory (" + std::to_string(duration_s) + " s long)");
  const int64_t want0 = first + static_cast<int64_t>(std::llround(o.start_s * 1e9));
  const int64_t want1 =
      o.seconds > 0.0 && o.start_s + o.seconds < duration_s ? want0 + static_cast<int64_t>(std::llround(o.seconds * 1e9)) : traj.back().t_ns;
  Trajectory crop;
  for (std::size_t i = 0; i < traj.size(); ++i) {
    if (traj[i].t_ns < want0 - 500'000'000 || traj[i].t_ns > want1 + 500'000'000) continue;
    if (!crop.empty() && traj[i].t_ns - crop.back().t_ns > kMaxGapNs && traj[i].t_ns > want0 && crop.back().t_ns < want1)
      throw IoError(file, line_of(i),
                    "gap of " + std::to_string(1e-9 * static_cast<double>(traj[i].t_ns - crop.back().t_ns)) +
                        " s in the trajectory before this pose (the simulator accepts at most 0.1 s)");
    crop.push_back(traj[i]);
  }
  if (crop.size() < 4) throw IoError(file, "fewer than 4 poses in the simulated window");
  const SplineTrajectory fitted = SplineTrajectory::fit(crop, o.knot_spacing_ns);
  s.t0_ = std::max(want0, fitted.start_ns() + kEdgeMarginNs);
  s.t1_ = std::min(want1, fitted.end_ns() - kEdgeMarginNs);
  if (s.t1_ - s.t0_ < 1'000'000'000) throw IoError(file, "the simulated window is shorter than 1 s (check --start and --seconds)");
  // Round-trip the control points through their text form, so that a folder's load() rebuilds
  // exactly this spline.
  s.motion_ = std::make_shared<SplineTrajectory>(parse_spline(
      spline_text(fitted.knot0_ns(), fitted.knot_spacing_ns(), fitted.control_positions(), fitted.control_rotations()), file));

  // Scene around the path of both cameras: the simulated window's, or the whole input trajectory's.
  std::vector<Vec3> path;
  auto enclose = [&](const SE3& T_w_b) {
    path.push_back(T_w_b.translation());
    for (int c = 0; c < 2; ++c) path.push_back((T_w_b * s.cams_[c].T_b_c).translation());
  };
  if (o.preset.room_encloses_trajectory) {
    for (const StampedPose& pose : traj) enclose(pose.T_w_b);
  } else {
    for (int64_t t = s.t0_; t <= s.t1_; t += 20'000'000) enclose(s.motion_->evaluate(t).T_w_b);
  }
  SceneDescription scene;
  if (o.scene_override) {
    scene = *o.scene_override;
  } else {
    scene = generate_scene(path, o.seed, o.preset.layout);
    scene.contrast_scale = o.preset.contrast_scale;
    scene.materials = o.preset.materials;
  }
  s.scene_ = std::make_shared<Scene>(std::move(scene));

  Rng rng(hash_combine(o.seed, 0xb1a5));
  for (int k = 0; k < 3; ++k) s.bias_gyro0_[k] = o.preset.bias_gyro_rad_s * rng.normal();
  for (int k = 0; k < 3; ++k) s.bias_accel0_[k] = o.preset.bias_accel_m_s2 * rng.normal();
  s.gain_phase_[0] = rng.uniform(0.0, 2.0 * M_PI);
  s.gain_phase_[1] = rng.uniform(0.0, 2.0 * M_PI);
  s.draw_errors();
  s.finish_setup();
  return s;
}

void Simulation::draw_errors() {
  // Streams of their own: the draws of the presets without errors stay as they were.
  const CalibrationErrorOptions& c = preset_.calibration_error;
  Rng rng(hash_combine(seed_, 0xca11b));
  auto n3 = [&rng] {
    Vec3 v;
    for (int k = 0; k < 3; ++k) v[k] = rng.normal();
    return v;
  };
  for (int cam = 0; cam < 2; ++cam) {
    for (int k = 0; k < 2; ++k) focal_scale_[cam][k] = 1.0 + c.focal_rel * rng.normal();
    for (int k = 0; k < 2; ++k) principal_offset_[cam][k] = c.principal_px * rng.normal();
    for (int k = 0; k < 4; ++k) distortion_scale_[cam][k] = 1.0 + c.distortion_rel * rng.normal();
  }
  const double deg = M_PI / 180.0;
  rig_rot_ = c.rig_rot_deg * deg * n3();
  rig_trans_ = c.rig_trans_m * n3();
  stereo_rot_ = c.stereo_rot_deg * deg * n3();
  stereo_trans_ = c.stereo_trans_m * n3();
  const ImuErrorOptions& e = preset_.imu_errors;
  Rng ri(hash_combine(seed_, 0x1e44));
  auto sensor_matrix = [&ri](double scale, double misalignment_rad) {
    Mat3 M = Mat3::Identity();
    for (int r = 0; r < 3; ++r)
      for (int k = 0; k < 3; ++k) M(r, k) += (r == k ? scale : misalignment_rad) * ri.normal();
    return M;
  };
  gyro_matrix_ = sensor_matrix(e.gyro_scale, e.gyro_misalignment_deg * deg);
  accel_matrix_ = sensor_matrix(e.accel_scale, e.accel_misalignment_deg * deg);
  imu_offset_ns_ = static_cast<int64_t>(std::llround(e.time_offset_s * 1e9));
}

void Simulation::build_true_rig() {
  // T_b_c0' = T_b_c0 Exp(rig), T_b_c1' = T_b_c0' T_c0_c1 Exp(stereo): the rig moves as one, and cam1
  // moves relative to cam0 as well.
  const bool exact = rig_rot_.isZero(0.0) && rig_trans_.isZero(0.0) && stereo_rot_.isZero(0.0) && stereo_trans_.isZero(0.0) &&
                     focal_scale_[0].isOnes(0.0) && focal_scale_[1].isOnes(0.0) && principal_offset_[0].isZero(0.0) &&
                     principal_offset_[1].isZero(0.0) && distortion_scale_[0].isOnes(0.0) && distortion_scale_[1].isOnes(0.0);
  if (exact) {  // bit for bit the written calibration (composing identities would round)
    rig_[0] = cams_[0];
    rig_[1] = cams_[1];
    return;
  }
  const SE3 rig(SO3::exp(rig_rot_), rig_trans_), stereo(SO3::exp(stereo_rot_), stereo_trans_);
  const SE3 T_b_c0 = cams_[0].T_b_c * rig;
  for (int cam = 0; cam < 2; ++cam) {
    rig_[cam] = cams_[cam];
    rig_[cam].T_b_c = cam == 0 ? T_b_c0 : T_b_c0 * (cams_[0].T_b_c.inverse() * cams_[1].T_b_c) * stereo;
    const auto* pin = dynamic_cast<const PinholeCamera*>(cams_[cam].model.get());
    if (!pin) throw std::invalid_argument("the simulator renders pinhole cameras only");
    Vec4 k = pin->intrinsics();
    k[0] *= focal_scale_[cam][0];
    k[1] *= focal_scale_[cam][1];
    k[2] += principal_offset_[cam][0];
    k[3] += principal_offset_[cam][1];
    const Vec4 d = pin->coefficients().cwiseProduct(distortion_scale_[cam]);
    rig_[cam].model = std::make_shared<PinholeCamera>(pin->width(), pin->height(), k, pin->distortion(), d);
  }
}

void Simulation::finish_setup() {
  const int64_t imu_period = static_cast<int64_t>(std::llround(1e9 / imu_.rate_hz));
  const int64_t cam_period = static_cast<int64_t>(std::llround(1e9 / cams_[0].rate_hz));
  imu_times_.clear();
  frame_times_.clear();
  for (int64_t t = t0_; t <= t1_; t += imu_period) imu_times_.push_back(t);
  for (int64_t t = t0_; t <= t1_; t += cam_period) frame_times_.push_back(t);
  const auto& ph = preset_.photometric;
  if (!(preset_.exposure_s >= 0.0 && preset_.exposure_s < 0.1)) throw std::invalid_argument("exposure_s must be in [0, 0.1)");
  if (!(ph.vignetting >= 0.0 && ph.vignetting < 1.0) || ph.max_blur_samples < 1 || !(ph.blur_step_px > 0.0) || !(ph.read_noise_dn >= 0.0) ||
      !(ph.shot_noise_dn >= 0.0) || !(ph.psf_sigma_px >= 0.0 && ph.psf_sigma_px <= 5.0) || !(ph.white_dn > 0.0) || !(preset_.gain_period_s > 0.0) || !(preset_.imu_noise_scale > 0.0))
    throw std::invalid_argument("photometric or noise values out of range");
  if (!(ph.edge_samples >= 0 && ph.edge_samples <= 8 && ph.anisotropic_samples >= 1 && ph.anisotropic_samples <= 16 && ph.edge_radiance_step > 0.0 &&
        ph.edge_depth_step > 0.0 && std::isfinite(ph.edge_radiance_step) && std::isfinite(ph.edge_depth_step)))
    throw std::invalid_argument("pixel-area values out of range (edge_samples 0-8, anisotropic_samples 1-16, steps > 0)");
  for (const auto& c : preset_.vignetting_centre_px)
    if (!(std::abs(c[0]) <= 100.0 && std::abs(c[1]) <= 100.0)) throw std::invalid_argument("the vignetting's centre must be within 100 px of the principal point");
  const auto& ae = preset_.auto_exposure;
  if (ae.enabled && !(ae.target_dn[0] > 0.0 && ae.target_dn[1] > 0.0 && ae.rate > 0.0 && ae.rate < 2.0 && ae.min_gain > 0.0 && ae.max_gain >= ae.min_gain))
    throw std::invalid_argument("auto-exposure values out of range");
  if (!(ae.update_frames >= 1 && ae.update_frames <= 100 && ae.step_rel >= 0.0 && ae.step_rel < 0.5))
    throw std::invalid_argument("auto-exposure update_frames must be in [1, 100], step_rel in [0, 0.5)");
  const BrightnessJitter& bj = preset_.jitter;
  if (!(bj.light_rel >= 0.0 && bj.light_rel < 0.1 && bj.camera_rel[0] >= 0.0 && bj.camera_rel[0] < 0.1 && bj.camera_rel[1] >= 0.0 && bj.camera_rel[1] < 0.1))
    throw std::invalid_argument("brightness jitter must be in [0, 0.1)");
  if (!(bj.body_rel[0] >= 0.0 && bj.body_rel[0] < 0.5 && bj.body_rel[1] >= 0.0 && bj.body_rel[1] < 0.5))
    throw std::invalid_argument("the vehicle body's flicker must be in [0, 0.5)");
  const auto& ce = preset_.calibration_error;
  for (double v : {ce.focal_rel, ce.principal_px, ce.distortion_rel, ce.rig_rot_deg, ce.rig_trans_m, ce.stereo_rot_deg, ce.stereo_trans_m})
    if (!(v >= 0.0 && v < 1.0)) throw std::invalid_argument("calibration error sigmas must be in [0, 1)");
  // The draws (from the seed, or from a record): a rig near the calibration, finite.
  for (int c = 0; c < 2; ++c)
    if (!((focal_scale_[c].array() > 0.5).all() && (focal_scale_[c].array() < 1.5).all() && principal_offset_[c].allFinite() &&
          principal_offset_[c].cwiseAbs().maxCoeff() < 50.0 && (distortion_scale_[c].array().abs() < 10.0).all()))
      throw std::invalid_argument("calibration error draws out of range (focal scale in (0.5, 1.5), principal offset below 50 px)");
  for (const Vec3* v : {&rig_rot_, &rig_trans_, &stereo_rot_, &stereo_trans_})
    if (!(v->allFinite() && v->cwiseAbs().maxCoeff() < 0.1)) throw std::invalid_argument("rig error draws out of range (below 0.1 rad and 0.1 m)");
  for (const Mat3* M : {&gyro_matrix_, &accel_matrix_})
    if (!(M->allFinite() && (*M - Mat3::Identity()).cwiseAbs().maxCoeff() < 0.2)) throw std::invalid_argument("IMU sensor matrices must be within 0.2 of identity");
  if (!(imu_offset_ns_ > -40'000'000 && imu_offset_ns_ < 40'000'000)) throw std::invalid_argument("IMU time offset must be below 40 ms");
  const auto& ie = preset_.imu_errors;
  for (double v : {ie.gyro_scale, ie.accel_scale, ie.gyro_misalignment_deg, ie.accel_misalignment_deg})
    if (!(v >= 0.0 && v < 1.0)) throw std::invalid_argument("IMU error sigmas must be in [0, 1)");
  if (!(ie.instability_tau_s > 0.0) || !(ie.gyro_instability_rad_s >= 0.0) || !(ie.accel_instability_m_s2 >= 0.0) || !(std::abs(ie.time_offset_s) < 0.04))
    throw std::invalid_argument("IMU error values out of range (time offset below 40 ms)");
  const VehicleBody& vb = preset_.vehicle_body;
  if (!(vb.radiance >= 0.0 && vb.rim_radiance >= 0.0 && vb.radiance < 100.0 && vb.rim_radiance < 100.0 && vb.rim_from >= 0.0 && vb.rim_from <= 1.0))
    throw std::invalid_argument("vehicle body radiances must be in [0, 100), rim_from in [0, 1]");
  if (vb.enabled() && !(vb.center_b.allFinite() && vb.semi_u_b.allFinite() && vb.semi_v_b.allFinite() && vb.center_b.norm() < 10.0 &&
                        vb.semi_u_b.norm() > 1e-4 && vb.semi_v_b.norm() > 1e-4 && vb.semi_u_b.norm() < 10.0 && vb.semi_v_b.norm() < 10.0 &&
                        std::abs(vb.semi_u_b.normalized().dot(vb.semi_v_b.normalized())) < 1e-3))
    throw std::invalid_argument("vehicle body: finite centre within 10 m, orthogonal semi-axes between 0.1 mm and 10 m");
  const int64_t half = static_cast<int64_t>(std::llround(0.5 * preset_.exposure_s * 1e9));
  const int64_t reach = std::abs(imu_offset_ns_);  // the IMU samples the motion this far past the window
  if (t0_ - half - reach < motion_->start_ns() || t1_ + half + reach > motion_->end_ns() || t1_ <= t0_)
    throw std::invalid_argument("the simulated window (with half an exposure each side) is not inside the spline");
  build_true_rig();  // after the checks: the camera constructor asserts on what they reject
  ae_[0].clear();
  ae_[1].clear();
}

SE3 Simulation::T_w_b(int64_t t_ns) const { return motion_->evaluate(t_ns).T_w_b; }
SE3 Simulation::T_w_c(int cam, int64_t t_ns) const { return T_w_b(t_ns) * rig_[cam].T_b_c; }

double Simulation::jitter(int cam, std::size_t frame) const {
  SULVIO_ASSERT(cam == 0 || cam == 1, "no such camera");
  const BrightnessJitter& j = preset_.jitter;
  if (!j.any()) return 1.0;
  const double light = Rng(hash_combine(hash_combine(seed_, 0x11647), frame)).normal();
  const double own = Rng(hash_combine(hash_combine(seed_, 0xca3e0 + static_cast<std::uint64_t>(cam)), frame)).normal();
  return std::exp(j.light_rel * light + j.camera_rel[cam] * own);
}

double Simulation::body_flicker(int cam, std::size_t frame) const {
  SULVIO_ASSERT(frame < frame_times_.size() && (cam == 0 || cam == 1), "no such frame or camera");
  const double rel = preset_.jitter.body_rel[cam];
  if (rel <= 0.0 || !preset_.vehicle_body.enabled()) return 1.0;
  return std::exp(rel * Rng(hash_combine(hash_combine(seed_, 0xb0d7f + static_cast<std::uint64_t>(cam)), frame)).normal());
}

double Simulation::exposure_gain(int cam, std::size_t frame) const {
  SULVIO_ASSERT(frame < frame_times_.size() && (cam == 0 || cam == 1), "no such frame or camera");
  const double g = gain(frame_times_[frame]) * jitter(cam, frame);
  return preset_.auto_exposure.enabled ? g * auto_exposure(cam)[frame] : g;
}

const std::vector<double>& Simulation::auto_exposure(int cam) const {
  SULVIO_ASSERT((cam == 0 || cam == 1) && preset_.auto_exposure.enabled, "no such camera, or no auto-exposure in this preset");
  static std::mutex m;
  std::lock_guard<std::mutex> lock(m);
  std::vector<double>& out = ae_[cam];
  if (!out.empty()) return out;
  // Metering: one ray per 16 x 16 tile of the sharp image at the exposure's middle, through the
  // vignetting, clipped at 255 DN. The gain of frame k corrects the error metered at frame k - 1;
  // frame 0 starts settled.
  const AutoExposureOptions& ae = preset_.auto_exposure;
  const CameraModel& model = *rig_[cam].model;
  const CameraRenderer& r = renderer(cam);
  const TextureBank& tex = bank();
  std::vector<std::pair<Vec3, double>> grid;  // bearing, vignetting
  for (int y = 8; y < model.height(); y += 16)
    for (int x = 8; x < model.width(); x += 16) {
      Vec3 b;
      if (model.unproject(Vec2(x, y), &b)) grid.emplace_back(b.normalized(), r.vignette(x, y));
    }
  const double fx = dynamic_cast<const PinholeCamera&>(model).intrinsics()[0];
  auto meter = [&](std::size_t frame, double g) {
    const SE3 T = T_w_c(cam, frame_times_[frame]);
    const double white = preset_.photometric.white_dn * gain(frame_times_[frame]) * jitter(cam, frame) * g;
    const double flicker = body_flicker(cam, frame);
    double sum = 0.0;
    Scene::PatchCache cache;
    for (const auto& [b, vig] : grid) {
      const Vec3 d = T.so3() * b;
      double rad = 0.0;
      if (const auto body = body_hit(cam, b)) {
        rad = body->radiance * flicker;
      } else if (const auto hit = scene_->intersect(T.translation(), d)) {
        rad = scene_->radiance(tex, hit->face, hit->p_w, d, hit->t / fx, &cache);
      }
      sum += std::min(255.0, white * vig * rad);
    }
    return grid.empty() ? ae.target_dn[cam] : sum / static_cast<double>(grid.size());
  };
  auto step = [&](double g, double metered) {
    return std::clamp(g * std::pow(ae.target_dn[cam] / std::max(metered, 1.0), ae.rate), ae.min_gain, ae.max_gain);
  };
  double g = 1.0;
  for (int k = 0; k < 30; ++k) g = step(g, meter(0, g));
  out.resize(frame_times_.size());
  if (ae.step_rel <= 0.0 && ae.update_frames == 1) {
    // The continuous controller, in the very operations of version 3: its folders re-render byte for
    // byte (the general loop below computes the same gains with other roundings).
    for (std::size_t f = 0; f < out.size(); ++f) {
      out[f] = g;
      g = step(g, meter(f, g));
    }
    return out;
  }
  // The continuous exposure c and the applied one, rounded on the camera's grid of steps.
  const double q = std::log1p(ae.step_rel);
  const double offset = to_unit(hash_combine(seed_, 0xae5e + static_cast<std::uint64_t>(cam)));
  // (The continuous exposure is held within [min_gain, max_gain]; the applied one stays on the grid,
  // up to half a step beyond.)
  auto applied = [&](double c) { return q > 0.0 ? std::exp(q * (std::round(std::log(c) / q - offset) + offset)) : c; };
  double c = g;
  g = applied(c);
  for (std::size_t f = 0; f < out.size(); ++f) {
    out[f] = g;
    if ((f + 1) % static_cast<std::size_t>(ae.update_frames) != 0) continue;
    // What the metering of frame f asks for, with the gain it was taken at.
    c = std::clamp(c * std::pow(g * ae.target_dn[cam] / (c * std::max(meter(f, g), 1.0)), ae.rate), ae.min_gain, ae.max_gain);
    g = applied(c);
  }
  return out;
}

double Simulation::gain(int64_t t_ns) const {
  const double tau = 1e-9 * static_cast<double>(t_ns - t0_), P = preset_.gain_period_s;
  return 1.0 + preset_.gain_amplitude * (0.7 * std::sin(2.0 * M_PI * tau / P + gain_phase_[0]) +
                                         0.3 * std::sin(2.0 * M_PI * tau / (0.37 * P) + gain_phase_[1]));
}

std::optional<SurfacePoint> Simulation::point_at(int cam, int64_t t_ns, const Vec2& uv) const {
  Vec3 b;
  if (!rig_[cam].model->unproject(uv, &b)) return std::nullopt;
  if (body_hit(cam, b)) return std::nullopt;  // the vehicle, not the world
  const SE3 T = T_w_c(cam, t_ns);
  const Vec3 d = T.so3() * b.normalized();
  const auto hit = scene_->intersect(T.translation(), d);
  if (!hit) return std::nullopt;
  SurfacePoint sp;
  sp.p_w = hit->p_w;
  sp.range_m = hit->t;
  sp.depth_m = (T.inverse() * hit->p_w).z();
  sp.face = hit->face;
  return sp;
}

std::optional<Vec3> Simulation::feature_point(int cam, int64_t t_ns, const Vec2& uv) const {
  std::optional<SurfacePoint> best;
  for (const Vec2& d : {Vec2(0, 0), Vec2(0.5, 0), Vec2(-0.5, 0), Vec2(0, 0.5), Vec2(0, -0.5)})
    if (const auto sp = point_at(cam, t_ns, uv + d))
      if (!best || sp->range_m < best->range_m - 1e-3) best = sp;
  if (!best) return std::nullopt;
  // The point of that surface under the pixel centre itself, when the centre sees it.
  if (const auto c = point_at(cam, t_ns, uv); c && c->face == best->face) return c->p_w;
  return best->p_w;
}

std::optional<Vec2> Simulation::project(int cam, int64_t t_ns, const Vec3& p_w, bool check_visible) const {
  const SE3 T = T_w_c(cam, t_ns);
  Vec2 uv;
  if (!rig_[cam].model->project(T.inverse() * p_w, &uv) || !rig_[cam].model->in_image(uv)) return std::nullopt;
  if (check_visible) {
    const Vec3 v = p_w - T.translation();
    const double dist = v.norm();
    // The direction has length dist, so the body is in front of the point when t < 1.
    if (const auto body = body_hit(cam, T.so3().inverse() * v))
      if (body->t < 1.0) return std::nullopt;
    const auto hit = scene_->intersect(T.translation(), v / dist);
    if (!hit || hit->t < dist - 1e-6 * (1.0 + dist)) return std::nullopt;
  }
  return uv;
}

const TextureBank& Simulation::bank() const {
  static std::mutex m;
  std::lock_guard<std::mutex> lock(m);
  if (!bank_) bank_ = std::make_shared<TextureBank>(hash_combine(seed_, 0x7e47), scene_->description().texture_size);
  return *bank_;
}

std::optional<VehicleBody::Hit> Simulation::body_hit(int cam, const Vec3& d_c) const {
  const SE3& T_b_c = cams_[cam].T_b_c;
  return preset_.vehicle_body.intersect(T_b_c.translation(), T_b_c.so3() * d_c);
}

const CameraRenderer& Simulation::renderer(int cam) const {
  static std::mutex m;
  std::lock_guard<std::mutex> lock(m);
  if (!renderers_[cam])
    renderers_[cam] = std::make_shared<CameraRenderer>(*rig_[cam].model, preset_.photometric, preset_.vehicle_body, cams_[cam].T_b_c,
                                                       Vec2(preset_.vignetting_centre_px[cam][0], preset_.vignetting_centre_px[cam][1]));
  return *renderers_[cam];
}

GrayImage Simulation::render(int cam, std::size_t frame, std::vector<float>* range_m, RenderTimings* timings) const {
  SULVIO_ASSERT(frame < frame_times_.size() && (cam == 0 || cam == 1), "no such frame or camera");
  const int64_t t = frame_times_[frame];
  const int64_t half = static_cast<int64_t>(std::llround(0.5 * preset_.exposure_s * 1e9));
  const ExposurePoses poses{T_w_c(cam, t - half), T_w_c(cam, t), T_w_c(cam, t + half)};
  GrayImage image;
  const std::uint64_t noise_seed = hash_combine(hash_combine(seed_, static_cast<std::uint64_t>(cam) + 0x1a9e), frame);
  const double g = exposure_gain(cam, frame);
  renderer(cam).render(*scene_, bank(), poses, g, noise_seed, &image, range_m, timings, body_flicker(cam, frame));
  return image;
}

void Simulation::render_sharp(int cam, int64_t t_ns, std::vector<float>* radiance, std::vector<float>* range_m) const {
  SULVIO_ASSERT(cam == 0 || cam == 1, "no such camera");
  renderer(cam).render_sharp(*scene_, bank(), T_w_c(cam, t_ns), radiance, range_m);
}

SynthesizedImu Simulation::imu(bool add_noise) const {
  ImuSynthesisOptions io;
  io.rate_hz = imu_.rate_hz;
  io.noise = imu_.noise;
  io.noise_scale = preset_.imu_noise_scale;
  io.initial_bias_gyro = bias_gyro0_;
  io.initial_bias_accel = bias_accel0_;
  io.seed = hash_combine(seed_, 0x1b0);
  io.add_noise = add_noise;
  io.gyro_matrix = gyro_matrix_;
  io.accel_matrix = accel_matrix_;
  io.time_offset_ns = imu_offset_ns_;
  io.gyro_instability_rad_s = preset_.imu_errors.gyro_instability_rad_s;
  io.accel_instability_m_s2 = preset_.imu_errors.accel_instability_m_s2;
  io.instability_tau_s = preset_.imu_errors.instability_tau_s;
  io.instability_seed = hash_combine(seed_, 0x6a55);
  return synthesize_imu(*motion_, t0_, t1_, io);
}

namespace {

void emit_box(YAML::Emitter& e, const Box& b) {
  e << YAML::Flow << YAML::BeginMap << YAML::Key << "lo" << YAML::Value << YAML::Flow << YAML::BeginSeq;
  for (int k = 0; k < 3; ++k) e << fmt17(b.lo[k]);
  e << YAML::EndSeq << YAML::Key << "hi" << YAML::Value << YAML::Flow << YAML::BeginSeq;
  for (int k = 0; k < 3; ++k) e << fmt17(b.hi[k]);
  e << YAML::EndSeq << YAML::Key << "albedo" << YAML::Value << fmt17(b.albedo) << YAML::EndMap;
}

/// The record's YAML, with yaml-cpp's errors as IoErrors that name the file and line.
YAML::Node read_record(const fs::path& record) {
  YAML::Node y;
  try {
    y = YAML::LoadFile(record.string());
  } catch (const YAML::Exception& e) {
    throw IoError(record, e.mark.line + 1, e.msg);
  }
  if (!y.IsMap()) throw IoError(record, "not a simulation record (expected a YAML map of keys)");
  return y;
}

void emit_vec(YAML::Emitter& e, const char* key, const Vec3& v) {
  e << YAML::Key << key << YAML::Value << YAML::Flow << YAML::BeginSeq;
  for (int k = 0; k < 3; ++k) e << fmt17(v[k]);
  e << YAML::EndSeq;
}

Box read_box(const YAML::Node& n, const fs::path& file) {
  Box b;
  b.lo = get_vec(n, "lo", file);
  b.hi = get_vec(n, "hi", file);
  b.albedo = get<double>(n, "albedo", file);
  return b;
}

}  // namespace

void Simulation::read_sensor_files(const fs::path& mav0, bool imu_already_scaled) {
  // Kept in memory: write() must not depend on the input still being there (it may be replaced).
  sensor_files_.clear();
  sensor_files_.emplace_back("cam0/sensor.yaml", read_text(mav0 / "cam0" / "sensor.yaml"));
  sensor_files_.emplace_back("cam1/sensor.yaml", read_text(mav0 / "cam1" / "sensor.yaml"));
  const std::string imu = read_text(mav0 / "imu0" / "sensor.yaml");
  sensor_files_.emplace_back("imu0/sensor.yaml", imu_already_scaled ? imu : scale_imu_yaml(imu, preset_.imu_noise_scale, mav0 / "imu0" / "sensor.yaml"));
  std::error_code ec;
  for (const char* extra : {"body.yaml", "state_groundtruth_estimate0/sensor.yaml"})
    if (fs::is_regular_file(mav0 / extra, ec)) sensor_files_.emplace_back(extra, read_text(mav0 / extra));
}

WriteStats Simulation::write(const fs::path& out, bool overwrite, const Progress& progress) const {
  const auto t_start = Clock::now();
  WriteStats st;
  // Everything goes to mav0.partial first; the finished folder replaces mav0 only at the end, so a
  // failed run leaves any previous mav0 as it was.
  const fs::path target = out / "mav0", mav0 = out / "mav0.partial";
  std::error_code ec;
  const bool exists = fs::exists(target, ec);
  if (exists && !overwrite) throw IoError(target, "already exists; pass --overwrite to replace it");
  if (exists) {
    const fs::path canon = fs::weakly_canonical(target);
    for (const fs::path& in : inputs_) {
      const auto rel = in.lexically_relative(canon);
      if (!rel.empty() && *rel.begin() != "..")
        throw IoError(target, "would overwrite an input of this simulation (" + in.string() + "); choose another --out");
    }
  }
  fs::remove_all(mav0, ec);
  for (const char* d : {"cam0/data", "cam1/data", "imu0", "state_groundtruth_estimate0", "sim"}) {
    fs::create_directories(mav0 / d, ec);
    if (ec) throw IoError(mav0 / d, "cannot create: " + ec.message());
  }
  // Sensor descriptions: the calibration's own files, byte for byte (the IMU densities scaled when
  // the preset scales the noise).
  for (const auto& [name, text] : sensor_files_) write_text(mav0 / name, text);

  // IMU and ground truth.
  auto t = Clock::now();
  const SynthesizedImu imu_data = imu();
  {
    std::string s = "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n";
    char buf[256];
    for (const ImuSample& m : imu_data.samples) {
      std::snprintf(buf, sizeof buf, "%lld,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g\n", static_cast<long long>(m.t_ns), m.gyro_rad_s.x(),
                    m.gyro_rad_s.y(), m.gyro_rad_s.z(), m.accel_m_s2.x(), m.accel_m_s2.y(), m.accel_m_s2.z());
      s += buf;
    }
    write_text(mav0 / "imu0" / "data.csv", s);
  }
  write_euroc_groundtruth(mav0 / "state_groundtruth_estimate0" / "data.csv", imu_data.truth);
  for (const char* cam : {"cam0", "cam1"}) {
    std::string s = "#timestamp [ns],filename\n";
    for (int64_t ft : frame_times_) s += std::to_string(ft) + "," + std::to_string(ft) + ".png\n";
    write_text(mav0 / cam / "data.csv", s);
  }
  st.imu_samples = imu_data.samples.size();

  // The record from which load() rebuilds this simulation.
  {
    const SceneDescription& d = scene_->description();
    YAML::Emitter e;
    e << YAML::Comment("sulvio simulation record: rebuilds the truth (and the images) of this folder");
    e << YAML::BeginMap;
    const bool pixel_area = preset_.photometric.edge_samples > 1 || preset_.photometric.anisotropic_samples > 1;
    const bool layout = custom_layout(preset_.layout);
    const bool euroc_keys = preset_.auto_exposure.enabled || preset_.photometric.psf_sigma_px > 0.0 || pixel_area || preset_.vignetting_displaced() || d.materials.region_m > 0.0 ||
                    preset_.calibration_error.any() || !gyro_matrix_.isIdentity(0.0) || !accel_matrix_.isIdentity(0.0) || imu_offset_ns_ != 0 ||
                    preset_.imu_errors.gyro_instability_rad_s > 0.0 || preset_.imu_errors.accel_instability_m_s2 > 0.0 ||
                    preset_.vehicle_body.enabled() || preset_.jitter.any() || layout || preset_.room_encloses_trajectory;
    e << YAML::Key << "format_version" << YAML::Value << current_format_version(euroc_keys);
    e << YAML::Key << "seed" << YAML::Value << std::to_string(seed_);
    e << YAML::Key << "t_start_ns" << YAML::Value << std::to_string(t0_) << YAML::Key << "t_end_ns" << YAML::Value << std::to_string(t1_);
    emit_vec(e, "initial_bias_gyro", bias_gyro0_);
    emit_vec(e, "initial_bias_accel", bias_accel0_);
    e << YAML::Key << "gain_phase" << YAML::Value << YAML::Flow << YAML::BeginSeq << fmt17(gain_phase_[0]) << fmt17(gain_phase_[1]) << YAML::EndSeq;
    e << YAML::Key << "preset" << YAML::Value << YAML::BeginMap;
    e << YAML::Key << "name" << YAML::Value << preset_.name;
    const std::pair<const char*, double> values[] = {{"imu_noise_scale", preset_.imu_noise_scale},
                                                     {"bias_gyro_rad_s", preset_.bias_gyro_rad_s},
                                                     {"bias_accel_m_s2", preset_.bias_accel_m_s2},
                                                     {"exposure_s", preset_.exposure_s},
                                                     {"gain_amplitude", preset_.gain_amplitude},
                                                     {"gain_period_s", preset_.gain_period_s},
                                                     {"contrast_scale", preset_.contrast_scale},
                                                     {"white_dn", preset_.photometric.white_dn},
                                                     {"vignetting", preset_.photometric.vignetting},
                                                     {"read_noise_dn", preset_.photometric.read_noise_dn},
                                                     {"shot_noise_dn", preset_.photometric.shot_noise_dn},
                                                     {"blur_step_px", preset_.photometric.blur_step_px}};
    for (const auto& [k, v] : values) e << YAML::Key << k << YAML::Value << fmt17(v);
    if (preset_.photometric.psf_sigma_px > 0.0) e << YAML::Key << "psf_sigma_px" << YAML::Value << fmt17(preset_.photometric.psf_sigma_px);
    if (preset_.vignetting_displaced()) {
      e << YAML::Key << "vignetting_centre_px" << YAML::Value << YAML::Flow << YAML::BeginSeq;
      for (const auto& c : preset_.vignetting_centre_px) e << YAML::Flow << YAML::BeginSeq << fmt17(c[0]) << fmt17(c[1]) << YAML::EndSeq;
      e << YAML::EndSeq;
    }
    e << YAML::Key << "max_blur_samples" << YAML::Value << preset_.photometric.max_blur_samples;
    if (pixel_area) {
      const PhotometricOptions& ph = preset_.photometric;
      e << YAML::Key << "pixel_area" << YAML::Value << YAML::Flow << YAML::BeginMap;
      e << YAML::Key << "edge_samples" << YAML::Value << ph.edge_samples << YAML::Key << "edge_radiance_step" << YAML::Value
        << fmt17(ph.edge_radiance_step) << YAML::Key << "edge_depth_step" << YAML::Value << fmt17(ph.edge_depth_step) << YAML::Key
        << "anisotropic_samples" << YAML::Value << ph.anisotropic_samples << YAML::EndMap;
    }
    // Written only when in use, so that the folders of the presets without them keep their bytes.
    const AutoExposureOptions& ae = preset_.auto_exposure;
    if (ae.enabled) {
      e << YAML::Key << "auto_exposure" << YAML::Value << YAML::Flow << YAML::BeginMap;
      e << YAML::Key << "target_dn" << YAML::Value << YAML::Flow << YAML::BeginSeq << fmt17(ae.target_dn[0]) << fmt17(ae.target_dn[1]) << YAML::EndSeq;
      e << YAML::Key << "rate" << YAML::Value << fmt17(ae.rate) << YAML::Key << "min_gain" << YAML::Value << fmt17(ae.min_gain) << YAML::Key
        << "max_gain" << YAML::Value << fmt17(ae.max_gain) << YAML::Key << "update_frames" << YAML::Value << ae.update_frames << YAML::Key
        << "step_rel" << YAML::Value << fmt17(ae.step_rel) << YAML::EndMap;
    }
    if (preset_.jitter.any()) {
      e << YAML::Key << "jitter" << YAML::Value << YAML::Flow << YAML::BeginMap;
      e << YAML::Key << "light_rel" << YAML::Value << fmt17(preset_.jitter.light_rel) << YAML::Key << "camera_rel" << YAML::Value << YAML::Flow
        << YAML::BeginSeq << fmt17(preset_.jitter.camera_rel[0]) << fmt17(preset_.jitter.camera_rel[1]) << YAML::EndSeq;
      if (preset_.jitter.body_rel[0] > 0.0 || preset_.jitter.body_rel[1] > 0.0)
        e << YAML::Key << "body_rel" << YAML::Value << YAML::Flow << YAML::BeginSeq << fmt17(preset_.jitter.body_rel[0]) << fmt17(preset_.jitter.body_rel[1])
          << YAML::EndSeq;
      e << YAML::EndMap;
    }
    CalibrationErrorOptions ce = preset_.calibration_error;
    if (ce.any()) {
      e << YAML::Key << "calibration_error" << YAML::Value << YAML::Flow << YAML::BeginMap;
      for (const auto& [k, v] : fields(ce)) e << YAML::Key << k << YAML::Value << fmt17(*v);
      e << YAML::EndMap;
    }
    ImuErrorOptions ie = preset_.imu_errors;
    const bool imu_errors = !gyro_matrix_.isIdentity(0.0) || !accel_matrix_.isIdentity(0.0) || imu_offset_ns_ != 0 ||
                            ie.gyro_instability_rad_s > 0.0 || ie.accel_instability_m_s2 > 0.0;
    if (imu_errors) {
      e << YAML::Key << "imu_errors" << YAML::Value << YAML::Flow << YAML::BeginMap;
      for (const auto& [k, v] : fields(ie)) e << YAML::Key << k << YAML::Value << fmt17(*v);
      e << YAML::EndMap;
    }
    if (const VehicleBody& vb = preset_.vehicle_body; vb.enabled()) {
      e << YAML::Key << "vehicle_body" << YAML::Value << YAML::BeginMap;
      emit_vec(e, "center_b", vb.center_b);
      emit_vec(e, "semi_u_b", vb.semi_u_b);
      emit_vec(e, "semi_v_b", vb.semi_v_b);
      e << YAML::Key << "radiance" << YAML::Value << fmt17(vb.radiance) << YAML::Key << "rim_radiance" << YAML::Value << fmt17(vb.rim_radiance)
        << YAML::Key << "rim_from" << YAML::Value << fmt17(vb.rim_from);
      e << YAML::EndMap;
    }
    if (preset_.room_encloses_trajectory) e << YAML::Key << "room_encloses_trajectory" << YAML::Value << true;
    if (layout) {
      SceneGenerationOptions l = preset_.layout;
      e << YAML::Key << "layout" << YAML::Value << YAML::Flow << YAML::BeginMap;
      for (const auto& [k, v] : fields(l)) e << YAML::Key << k << YAML::Value << fmt17(*v);
      e << YAML::EndMap;
    }
    e << YAML::EndMap;
    if (ce.any()) {
      // The draws, and the rig they give (the rig is rebuilt from the draws; its values are for readers).
      e << YAML::Key << "true_rig" << YAML::Value << YAML::BeginMap;
      for (int c = 0; c < 2; ++c) {
        e << YAML::Key << (c == 0 ? "cam0" : "cam1") << YAML::Value << YAML::BeginMap;
        auto seq = [&](const char* key, const double* v, int n) {
          e << YAML::Key << key << YAML::Value << YAML::Flow << YAML::BeginSeq;
          for (int k = 0; k < n; ++k) e << fmt17(v[k]);
          e << YAML::EndSeq;
        };
        seq("focal_scale", focal_scale_[c].data(), 2);
        seq("principal_offset_px", principal_offset_[c].data(), 2);
        seq("distortion_scale", distortion_scale_[c].data(), 4);
        const auto& pin = dynamic_cast<const PinholeCamera&>(*rig_[c].model);
        seq("intrinsics", pin.intrinsics().data(), 4);
        seq("distortion_coefficients", pin.coefficients().data(), 4);
        const Eigen::Quaterniond& q = rig_[c].T_b_c.so3().quaternion();
        const double pose[7] = {rig_[c].T_b_c.translation().x(), rig_[c].T_b_c.translation().y(), rig_[c].T_b_c.translation().z(), q.x(), q.y(), q.z(), q.w()};
        seq("T_b_c_xyz_qxyzw", pose, 7);
        e << YAML::EndMap;
      }
      emit_vec(e, "rig_rotation_rad", rig_rot_);
      emit_vec(e, "rig_translation_m", rig_trans_);
      emit_vec(e, "stereo_rotation_rad", stereo_rot_);
      emit_vec(e, "stereo_translation_m", stereo_trans_);
      e << YAML::EndMap;
    }
    if (imu_errors) {
      e << YAML::Key << "true_imu" << YAML::Value << YAML::BeginMap;
      for (const auto& [key, M] : {std::pair<const char*, const Mat3*>{"gyro_matrix", &gyro_matrix_}, {"accel_matrix", &accel_matrix_}}) {
        e << YAML::Key << key << YAML::Value << YAML::Flow << YAML::BeginSeq;
        for (int r = 0; r < 3; ++r)
          for (int k = 0; k < 3; ++k) e << fmt17((*M)(r, k));
        e << YAML::EndSeq;
      }
      e << YAML::Key << "time_offset_ns" << YAML::Value << std::to_string(imu_offset_ns_);
      e << YAML::EndMap;
    }
    e << YAML::Key << "scene" << YAML::Value << YAML::BeginMap;
    e << YAML::Key << "seed" << YAML::Value << std::to_string(d.seed);
    e << YAML::Key << "patch_m" << YAML::Value << fmt17(d.patch_m);
    e << YAML::Key << "texel_min_m" << YAML::Value << fmt17(d.texel_min_m) << YAML::Key << "texel_max_m" << YAML::Value << fmt17(d.texel_max_m);
    e << YAML::Key << "contrast_scale" << YAML::Value << fmt17(d.contrast_scale);
    e << YAML::Key << "texture_size" << YAML::Value << d.texture_size;
    if (d.materials.region_m > 0.0) {
      SceneMaterials mt = d.materials;
      e << YAML::Key << "materials" << YAML::Value << YAML::Flow << YAML::BeginMap;
      for (const auto& [k, v] : fields(mt)) e << YAML::Key << k << YAML::Value << fmt17(*v);
      e << YAML::EndMap;
      if (mt.markings()) {
        e << YAML::Key << "markings" << YAML::Value << YAML::Flow << YAML::BeginMap;
        for (const auto& [k, v] : marking_fields(mt)) e << YAML::Key << k << YAML::Value << fmt17(*v);
        if (mt.marking_tape_share > 0.0) e << YAML::Key << "marking_tape_share" << YAML::Value << fmt17(mt.marking_tape_share);
        e << YAML::EndMap;
      }
    }
    e << YAML::Key << "room" << YAML::Value;
    emit_box(e, d.room);
    e << YAML::Key << "boxes" << YAML::Value << YAML::BeginSeq;
    for (const Box& b : d.boxes) emit_box(e, b);
    e << YAML::EndSeq;
    e << YAML::Key << "markers" << YAML::Value << YAML::BeginSeq;
    for (const Marker& m : d.markers) {
      e << YAML::Flow << YAML::BeginMap;
      emit_vec(e, "center", m.center_w);
      e << YAML::Key << "sigma_m" << YAML::Value << fmt17(m.sigma_m) << YAML::Key << "amplitude" << YAML::Value << fmt17(m.amplitude)
        << YAML::EndMap;
    }
    e << YAML::EndSeq << YAML::EndMap << YAML::EndMap;
    write_text(mav0 / "sim" / "scene.yaml", std::string(e.c_str()) + "\n");
    write_text(mav0 / "sim" / "spline.txt",
               spline_text(motion_->knot0_ns(), motion_->knot_spacing_ns(), motion_->control_positions(), motion_->control_rotations()));
  }
  st.imu_ms = ms_since(t);

  // Images: one thread per camera; each image depends only on (seed, camera, frame).
  bank();
  renderer(0);
  renderer(1);
  if (preset_.auto_exposure.enabled) auto_exposure(0), auto_exposure(1);
  const std::size_t n = frame_times_.size();
  std::atomic<std::size_t> done[2] = {0, 0};
  std::mutex report;
  std::exception_ptr failure[2];
  RenderTimings timings[2];
  double encode_ms[2] = {0, 0}, write_ms[2] = {0, 0};
  std::atomic<bool> stop{false};
  auto work = [&](int cam) {
    try {
      const fs::path dir = mav0 / (cam == 0 ? "cam0" : "cam1") / "data";
      for (std::size_t f = 0; f < n && !stop; ++f) {
        const bool sample_depth = cam == 0 && f % 10 == 0;
        std::vector<float> range;
        const GrayImage image = render(cam, f, sample_depth ? &range : nullptr, &timings[cam]);
        if (sample_depth)
          for (std::size_t i = 0; i < range.size(); i += 97)
            if (range[i] > 0.0f && !renderer(cam).body_pixel(i)) st.depth_samples_m.push_back(range[i]);  // the scene's, not the vehicle's
        auto te = Clock::now();
        const std::vector<std::uint8_t> png = encode_gray_png(image);  // zlib Huffman-only: fastest and smallest on noisy images
        encode_ms[cam] += ms_since(te);
        te = Clock::now();
        write_text(dir / (std::to_string(frame_times_[f]) + ".png"), std::string(png.begin(), png.end()));
        write_ms[cam] += ms_since(te);
        done[cam] = f + 1;
        if (cam == 0 && progress && f + 1 < n) {
          std::lock_guard<std::mutex> lock(report);
          progress(std::min(done[0].load(), done[1].load()), n);
        }
      }
    } catch (...) {
      failure[cam] = std::current_exception();
      stop = true;
    }
  };
  std::thread other(work, 1);
  work(0);
  other.join();
  for (const auto& f : failure)
    if (f) std::rethrow_exception(f);
  if (progress) progress(n, n);
  st.frames = n;
  for (int c = 0; c < 2; ++c) {
    st.render.raycast_ms += timings[c].raycast_ms;
    st.render.blur_ms += timings[c].blur_ms;
    st.render.photometric_ms += timings[c].photometric_ms;
    st.encode_ms += encode_ms[c];
    st.write_ms += write_ms[c];
  }
  if (exists) {
    fs::remove_all(target, ec);
    if (ec) throw IoError(target, "cannot remove the previous folder: " + ec.message() + " (the new one is in mav0.partial)");
  }
  fs::rename(mav0, target, ec);
  if (ec) throw IoError(mav0, "cannot rename to mav0: " + ec.message());
  st.seconds_total = 1e-3 * ms_since(t_start);
  return st;
}

int Simulation::record_format_version(const fs::path& root) {
  const fs::path record = mav0_of(root) / "sim" / "scene.yaml";
  if (!fs::exists(record)) return 0;
  return get<int>(read_record(record), "format_version", record);
}

int Simulation::current_format_version(bool euroc_keys) { return euroc_keys ? kFormatVersionEuroc : kFormatVersion; }

Simulation Simulation::load(const fs::path& root) {
  const fs::path mav0 = mav0_of(root);
  const fs::path record = require_file(mav0 / "sim" / "scene.yaml", "simulation record (not a folder written by 'sulvio simulate'?)");
  const YAML::Node y = read_record(record);
  const int version = get<int>(y, "format_version", record);
  if (version < kFormatVersion || version > kFormatVersionEuroc)  // every version from 1 to the current one is read
    throw IoError(record, "unsupported format_version " + std::to_string(version));

  try {
    return load_record(y, version, record, mav0);
  } catch (const IoError&) {
    throw;
  } catch (const std::exception& e) {  // std::stoull, yaml-cpp conversions, invalid values
    throw IoError(record, std::string("invalid simulation record: ") + e.what());
  }
}

Simulation Simulation::load_record(const YAML::Node& y, int version, const fs::path& record, const fs::path& mav0) {
  Simulation s;
  s.inputs_ = {fs::weakly_canonical(mav0)};
  s.cams_[0] = load_euroc_camera(require_file(mav0 / "cam0" / "sensor.yaml", "camera calibration"), "cam0");
  s.cams_[1] = load_euroc_camera(require_file(mav0 / "cam1" / "sensor.yaml", "camera calibration"), "cam1");
  // The IMU file may hold scaled densities; the record's scale applies to the originals.
  s.imu_ = load_euroc_imu(require_file(mav0 / "imu0" / "sensor.yaml", "IMU calibration"));
  s.seed_ = std::stoull(get<std::string>(y, "seed", record));
  s.t0_ = std::stoll(get<std::string>(y, "t_start_ns", record));
  s.t1_ = std::stoll(get<std::string>(y, "t_end_ns", record));
  s.bias_gyro0_ = get_vec(y, "initial_bias_gyro", record);
  s.bias_accel0_ = get_vec(y, "initial_bias_accel", record);
  const YAML::Node phase = y["gain_phase"];
  if (!phase || phase.size() != 2) throw IoError(record, "'gain_phase' must be a list of 2 numbers");
  s.gain_phase_[0] = phase[0].as<double>();
  s.gain_phase_[1] = phase[1].as<double>();
  const YAML::Node p = y["preset"];
  if (!p) throw IoError(record, "missing key 'preset'");
  Preset& pr = s.preset_;
  pr.name = get<std::string>(p, "name", record);
  pr.imu_noise_scale = get<double>(p, "imu_noise_scale", record);
  pr.bias_gyro_rad_s = get<double>(p, "bias_gyro_rad_s", record);
  pr.bias_accel_m_s2 = get<double>(p, "bias_accel_m_s2", record);
  pr.exposure_s = get<double>(p, "exposure_s", record);
  pr.gain_amplitude = get<double>(p, "gain_amplitude", record);
  pr.gain_period_s = get<double>(p, "gain_period_s", record);
  pr.contrast_scale = get<double>(p, "contrast_scale", record);
  pr.photometric.white_dn = get<double>(p, "white_dn", record);
  pr.photometric.vignetting = get<double>(p, "vignetting", record);
  pr.photometric.read_noise_dn = get<double>(p, "read_noise_dn", record);
  pr.photometric.shot_noise_dn = get<double>(p, "shot_noise_dn", record);
  pr.photometric.blur_step_px = get<double>(p, "blur_step_px", record);
  pr.photometric.max_blur_samples = get<int>(p, "max_blur_samples", record);
  if (p["psf_sigma_px"]) pr.photometric.psf_sigma_px = get<double>(p, "psf_sigma_px", record);
  if (const YAML::Node v = p["vignetting_centre_px"]) {
    if (version < kFormatVersionEurocV8)
      throw IoError(record, v.Mark().line + 1, "'vignetting_centre_px' needs format_version " + std::to_string(kFormatVersionEurocV8));
    if (!v.IsSequence() || v.size() != 2 || !v[0].IsSequence() || v[0].size() != 2 || !v[1].IsSequence() || v[1].size() != 2)
      throw IoError(record, v.Mark().line + 1, "'vignetting_centre_px' must be two pairs of numbers (cam0, cam1), px");
    for (int c = 0; c < 2; ++c)
      for (int k = 0; k < 2; ++k) pr.vignetting_centre_px[c][k] = v[c][k].as<double>();
  }
  if (const YAML::Node a = p["pixel_area"]) {
    if (version < kFormatVersionEurocV3)
      throw IoError(record, a.Mark().line + 1, "'pixel_area' needs format_version " + std::to_string(kFormatVersionEurocV3));
    PhotometricOptions& ph = pr.photometric;
    ph.edge_samples = get<int>(a, "edge_samples", record);
    ph.edge_radiance_step = get<double>(a, "edge_radiance_step", record);
    ph.edge_depth_step = get<double>(a, "edge_depth_step", record);
    ph.anisotropic_samples = get<int>(a, "anisotropic_samples", record);
  }
  if (const YAML::Node a = p["auto_exposure"]) {
    AutoExposureOptions& ae = pr.auto_exposure;
    ae.enabled = true;
    const YAML::Node t = a["target_dn"];
    if (!t || !t.IsSequence() || t.size() != 2) throw IoError(record, a.Mark().line + 1, "'target_dn' must be a list of 2 numbers");
    ae.target_dn[0] = t[0].as<double>();
    ae.target_dn[1] = t[1].as<double>();
    ae.rate = get<double>(a, "rate", record);
    ae.min_gain = get<double>(a, "min_gain", record);
    ae.max_gain = get<double>(a, "max_gain", record);
    if (version >= kFormatVersionEurocV4) {  // written by every record of version 4 or later with an auto-exposure
      ae.update_frames = get<int>(a, "update_frames", record);
      ae.step_rel = get<double>(a, "step_rel", record);
    } else if (a["update_frames"] || a["step_rel"]) {
      throw IoError(record, a.Mark().line + 1, "the auto-exposure's steps need format_version " + std::to_string(kFormatVersionEurocV4));
    }
  }
  if (const YAML::Node j = p["jitter"]) {
    if (version < kFormatVersionEurocV4)
      throw IoError(record, j.Mark().line + 1, "'jitter' needs format_version " + std::to_string(kFormatVersionEurocV4));
    pr.jitter.light_rel = get<double>(j, "light_rel", record);
    const YAML::Node c = j["camera_rel"];
    if (!c || !c.IsSequence() || c.size() != 2) throw IoError(record, j.Mark().line + 1, "'camera_rel' must be a list of 2 numbers");
    pr.jitter.camera_rel[0] = c[0].as<double>();
    pr.jitter.camera_rel[1] = c[1].as<double>();
    if (const YAML::Node b = j["body_rel"]) {
      if (version < kFormatVersionEurocV10)
        throw IoError(record, b.Mark().line + 1, "'body_rel' needs format_version " + std::to_string(kFormatVersionEurocV10));
      if (!b.IsSequence() || b.size() != 2) throw IoError(record, b.Mark().line + 1, "'body_rel' must be a list of 2 numbers");
      pr.jitter.body_rel[0] = b[0].as<double>();
      pr.jitter.body_rel[1] = b[1].as<double>();
    }
  }
  if (const YAML::Node c = p["calibration_error"])
    for (const auto& [k, v] : fields(pr.calibration_error)) *v = get<double>(c, k, record);
  if (const YAML::Node i = p["imu_errors"])
    for (const auto& [k, v] : fields(pr.imu_errors)) *v = get<double>(i, k, record);
  if (const YAML::Node b = p["vehicle_body"]) {
    VehicleBody& vb = pr.vehicle_body;
    vb.center_b = get_vec(b, "center_b", record);
    vb.semi_u_b = get_vec(b, "semi_u_b", record);
    vb.semi_v_b = get_vec(b, "semi_v_b", record);
    vb.radiance = get<double>(b, "radiance", record);
    vb.rim_radiance = get<double>(b, "rim_radiance", record);
    vb.rim_from = get<double>(b, "rim_from", record);
    if (!vb.enabled()) throw IoError(record, b.Mark().line + 1, "'vehicle_body' needs a radiance > 0");
  }
  if (const YAML::Node r = p["room_encloses_trajectory"]) {
    if (version < kFormatVersionEurocV7)
      throw IoError(record, r.Mark().line + 1, "'room_encloses_trajectory' needs format_version " + std::to_string(kFormatVersionEurocV7));
    pr.room_encloses_trajectory = get<bool>(p, "room_encloses_trajectory", record);
  }
  if (const YAML::Node l = p["layout"]) {  // the boxes are in the scene; the layout that placed them, for readers and re-use
    if (version < kFormatVersionEurocV5) throw IoError(record, l.Mark().line + 1, "'layout' needs format_version " + std::to_string(kFormatVersionEurocV5));
    for (const auto& [k, v] : fields(pr.layout)) {
      *v = get<double>(l, k, record);
      if (!(std::isfinite(*v) && *v > 0.0)) throw IoError(record, l.Mark().line + 1, std::string("'layout': ") + k + " must be a positive number");
    }
  }
  auto read_list = [&](const YAML::Node& n, const char* key, double* out, int count) {
    const YAML::Node c = n[key];
    if (!c || !c.IsSequence() || static_cast<int>(c.size()) != count)
      throw IoError(record, n.Mark().line + 1, std::string("'") + key + "' must be a list of " + std::to_string(count) + " numbers");
    for (int k = 0; k < count; ++k) {
      out[k] = c[k].as<double>();
      if (!std::isfinite(out[k])) throw IoError(record, c.Mark().line + 1, std::string("'") + key + "' must hold finite numbers");
    }
  };
  if (const YAML::Node r = y["true_rig"]) {
    for (int c = 0; c < 2; ++c) {
      const YAML::Node cam = r[c == 0 ? "cam0" : "cam1"];
      if (!cam) throw IoError(record, r.Mark().line + 1, "'true_rig' needs cam0 and cam1");
      read_list(cam, "focal_scale", s.focal_scale_[c].data(), 2);
      read_list(cam, "principal_offset_px", s.principal_offset_[c].data(), 2);
      read_list(cam, "distortion_scale", s.distortion_scale_[c].data(), 4);
    }
    s.rig_rot_ = get_vec(r, "rig_rotation_rad", record);
    s.rig_trans_ = get_vec(r, "rig_translation_m", record);
    s.stereo_rot_ = get_vec(r, "stereo_rotation_rad", record);
    s.stereo_trans_ = get_vec(r, "stereo_translation_m", record);
  } else if (pr.calibration_error.any()) {
    throw IoError(record, "a calibration error without 'true_rig'");
  }
  if (const YAML::Node t = y["true_imu"]) {
    double g[9], a[9];
    read_list(t, "gyro_matrix", g, 9);
    read_list(t, "accel_matrix", a, 9);
    for (int r = 0; r < 3; ++r)
      for (int k = 0; k < 3; ++k) s.gyro_matrix_(r, k) = g[3 * r + k], s.accel_matrix_(r, k) = a[3 * r + k];
    s.imu_offset_ns_ = std::stoll(get<std::string>(t, "time_offset_ns", record));
  }
  if (pr.imu_noise_scale != 1.0) {
    const double k = 1.0 / pr.imu_noise_scale;
    s.imu_.noise.gyro_noise_density *= k;
    s.imu_.noise.gyro_random_walk *= k;
    s.imu_.noise.accel_noise_density *= k;
    s.imu_.noise.accel_random_walk *= k;
  }
  const YAML::Node sc = y["scene"];
  if (!sc) throw IoError(record, "missing key 'scene'");
  SceneDescription d;
  d.seed = std::stoull(get<std::string>(sc, "seed", record));
  d.patch_m = get<double>(sc, "patch_m", record);
  d.texel_min_m = get<double>(sc, "texel_min_m", record);
  d.texel_max_m = get<double>(sc, "texel_max_m", record);
  d.contrast_scale = get<double>(sc, "contrast_scale", record);
  d.texture_size = get<int>(sc, "texture_size", record);
  if (const YAML::Node mt = sc["materials"])
    for (const auto& [k, v] : fields(d.materials)) *v = get<double>(mt, k, record);
  if (const YAML::Node mk = sc["markings"]) {
    if (version < kFormatVersionEurocV5) throw IoError(record, mk.Mark().line + 1, "'markings' need format_version " + std::to_string(kFormatVersionEurocV5));
    if (!sc["materials"]) throw IoError(record, mk.Mark().line + 1, "'markings' need 'materials'");
    for (const auto& [k, v] : marking_fields(d.materials)) *v = get<double>(mk, k, record);
    if (const YAML::Node t = mk["marking_tape_share"]) {
      if (version < kFormatVersionEurocV7)
        throw IoError(record, t.Mark().line + 1, "'marking_tape_share' needs format_version " + std::to_string(kFormatVersionEurocV7));
      d.materials.marking_tape_share = get<double>(mk, "marking_tape_share", record);
    }
  }
  if (!sc["room"]) throw IoError(record, "missing key 'room'");
  d.room = read_box(sc["room"], record);
  for (const YAML::Node& b : sc["boxes"]) d.boxes.push_back(read_box(b, record));
  for (const YAML::Node& m : sc["markers"]) d.markers.push_back({get_vec(m, "center", record), get<double>(m, "sigma_m", record), get<double>(m, "amplitude", record)});
  s.scene_ = std::make_shared<Scene>(std::move(d));
  const fs::path spline = require_file(mav0 / "sim" / "spline.txt", "simulation spline");
  s.motion_ = std::make_shared<SplineTrajectory>(parse_spline(read_text(spline), spline));
  s.read_sensor_files(mav0, true);
  s.finish_setup();
  return s;
}

}  // namespace sulvio::sim

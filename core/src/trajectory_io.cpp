#include "sulvio/core/trajectory_io.hpp"

#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <memory>

#include "csv.hpp"
#include "sulvio/core/io_error.hpp"

namespace sulvio {
namespace {

namespace fs = std::filesystem;

Eigen::Quaterniond checked_quaternion(double w, double x, double y, double z, const csv::LineReader& r) {
  const Eigen::Quaterniond q(w, x, y, z);
  const double n = q.norm();
  if (std::abs(n - 1.0) > 1e-3) r.fail("quaternion norm is " + std::to_string(n) + ", expected 1");
  return q.normalized();
}

struct FileCloser {
  void operator()(std::FILE* f) const {
    if (f) std::fclose(f);
  }
};
using File = std::unique_ptr<std::FILE, FileCloser>;

File open_for_write(const fs::path& path) {
  if (path.has_parent_path()) {
    std::error_code ec;
    fs::create_directories(path.parent_path(), ec);
  }
  File f(std::fopen(path.c_str(), "w"));
  if (!f) throw IoError(path, "cannot open for writing");
  return f;
}

void close_checked(File f, const fs::path& path) {
  if (std::ferror(f.get()) || std::fclose(f.release()) != 0) throw IoError(path, "write failed");
}


}  // namespace

TrajectoryFormat detect_trajectory_format(const fs::path& path) {
  csv::LineReader r(path);
  std::string_view line;
  if (!r.next(&line)) throw IoError(path, "no data rows (empty trajectory)");
  if (line.find(',') != std::string_view::npos) return TrajectoryFormat::kEurocCsv;
  if (r.split(line, " \t", true).size() >= 8) return TrajectoryFormat::kTum;
  r.fail("unrecognised trajectory format: expected TUM 't x y z qx qy qz qw' or EuRoC csv");
}

Trajectory read_trajectory(const fs::path& path, std::vector<std::size_t>* source_lines) {
  return detect_trajectory_format(path) == TrajectoryFormat::kTum ? read_tum(path, source_lines) : read_euroc_poses(path, source_lines);
}

Trajectory read_tum(const fs::path& path, std::vector<std::size_t>* source_lines) {
  if (source_lines) source_lines->clear();
  csv::LineReader r(path);
  csv::MonotonicCheck mono;
  Trajectory out;
  std::string_view line;
  while (r.next(&line)) {
    const auto f = r.split(line, " \t", true);
    if (f.size() != 8) r.fail("expected 8 fields 't x y z qx qy qz qw', found " + std::to_string(f.size()));
    StampedPose p;
    p.t_ns = r.seconds_to_ns(f[0], "timestamp");
    mono(p.t_ns, r);
    const Vec3 t(r.to_double(f[1], "x"), r.to_double(f[2], "y"), r.to_double(f[3], "z"));
    const double qx = r.to_double(f[4], "qx"), qy = r.to_double(f[5], "qy"), qz = r.to_double(f[6], "qz"),
                 qw = r.to_double(f[7], "qw");
    p.T_w_b = SE3(checked_quaternion(qw, qx, qy, qz, r), t);
    out.push_back(p);
    if (source_lines) source_lines->push_back(r.line_number());
  }
  if (out.empty()) throw IoError(path, "no data rows (empty trajectory)");
  return out;
}

Trajectory read_euroc_poses(const fs::path& path, std::vector<std::size_t>* source_lines) {
  if (source_lines) source_lines->clear();
  csv::LineReader r(path);
  csv::MonotonicCheck mono;
  Trajectory out;
  std::string_view line;
  while (r.next(&line)) {
    const auto f = r.split(line, ",", false);
    if (f.size() < 8) r.fail("expected at least 8 fields 't_ns, px, py, pz, qw, qx, qy, qz', found " + std::to_string(f.size()));
    StampedPose p;
    p.t_ns = r.to_ns(f[0], "timestamp [ns]");
    mono(p.t_ns, r);
    const Vec3 t(r.to_double(f[1], "px"), r.to_double(f[2], "py"), r.to_double(f[3], "pz"));
    p.T_w_b = SE3(checked_quaternion(r.to_double(f[4], "qw"), r.to_double(f[5], "qx"), r.to_double(f[6], "qy"),
                                     r.to_double(f[7], "qz"), r),
                  t);
    out.push_back(p);
    if (source_lines) source_lines->push_back(r.line_number());
  }
  if (out.empty()) throw IoError(path, "no data rows (empty trajectory)");
  return out;
}

std::vector<GroundTruthState> read_euroc_groundtruth(const fs::path& path) {
  csv::LineReader r(path);
  csv::MonotonicCheck mono;
  std::vector<GroundTruthState> out;
  std::string_view line;
  static const char* names[] = {"px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz",
                                "bwx", "bwy", "bwz", "bax", "bay", "baz"};
  while (r.next(&line)) {
    const auto f = r.split(line, ",", false);
    if (f.size() != 17) r.fail("expected 17 fields (t, p, q_wxyz, v, b_w, b_a), found " + std::to_string(f.size()));
    GroundTruthState s;
    s.t_ns = r.to_ns(f[0], "timestamp [ns]");
    mono(s.t_ns, r);
    double v[16];
    for (int i = 0; i < 16; ++i) v[i] = r.to_double(f[static_cast<std::size_t>(i + 1)], names[i]);
    s.T_w_b = SE3(checked_quaternion(v[3], v[4], v[5], v[6], r), Vec3(v[0], v[1], v[2]));
    s.v_w = Vec3(v[7], v[8], v[9]);
    s.b_g = Vec3(v[10], v[11], v[12]);
    s.b_a = Vec3(v[13], v[14], v[15]);
    out.push_back(s);
  }
  if (out.empty()) throw IoError(path, "no data rows (empty ground truth)");
  return out;
}

std::string tum_line(const StampedPose& p) {
  const Vec3& t = p.T_w_b.translation();
  const Eigen::Quaterniond& q = p.T_w_b.quaternion();
  const char* sign = p.t_ns < 0 ? "-" : "";
  const long long a = p.t_ns < 0 ? -static_cast<long long>(p.t_ns) : static_cast<long long>(p.t_ns);
  char buf[256];
  std::snprintf(buf, sizeof buf, "%s%lld.%09lld %.9f %.9f %.9f %.9f %.9f %.9f %.9f\n", sign, a / 1'000'000'000LL, a % 1'000'000'000LL, t.x(),
                t.y(), t.z(), q.x(), q.y(), q.z(), q.w());
  return buf;
}

void write_tum(const fs::path& path, const Trajectory& traj) {
  File f = open_for_write(path);
  std::fputs(kTumHeader, f.get());
  for (const auto& p : traj) std::fputs(tum_line(p).c_str(), f.get());
  close_checked(std::move(f), path);
}

void write_euroc_groundtruth(const fs::path& path, const std::vector<GroundTruthState>& states) {
  File f = open_for_write(path);
  std::fprintf(f.get(),
               "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
               "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], "
               "b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], "
               "b_a_RS_S_z [m s^-2]\n");
  for (const auto& s : states) {
    const Vec3& t = s.T_w_b.translation();
    const Eigen::Quaterniond& q = s.T_w_b.quaternion();
    std::fprintf(f.get(), "%lld,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g\n",
                 static_cast<long long>(s.t_ns), t.x(), t.y(), t.z(), q.w(), q.x(), q.y(), q.z(), s.v_w.x(), s.v_w.y(), s.v_w.z(), s.b_g.x(),
                 s.b_g.y(), s.b_g.z(), s.b_a.x(), s.b_a.y(), s.b_a.z());
  }
  close_checked(std::move(f), path);
}

}  // namespace sulvio

#include "sulvio/core/euroc.hpp"

#include <algorithm>
#include <cstdio>

#include "csv.hpp"
#include "sulvio/core/io_error.hpp"
#include "sulvio/core/trajectory_io.hpp"

namespace sulvio {
namespace {

namespace fs = std::filesystem;

void require_dir(const fs::path& p) {
  std::error_code ec;
  if (!fs::is_directory(p, ec)) throw IoError(p, "folder not found");
}

/// Rows out of time order listed one by one (then only counted).
constexpr std::size_t kListedRows = 10;

/// A stream meant to be strictly increasing, with the rows to drop marked (why[i] non-empty): a row
/// not after the last kept one (a duplicate, or going backwards); and a row after its successor when
/// that successor fits after the last kept row (one stamp too far ahead, a typo, say), so that one
/// bad row never takes the rows after it along.
std::vector<std::string> unsorted_rows(const std::vector<int64_t>& t, const std::vector<std::size_t>& line) {
  std::vector<std::string> why(t.size());
  std::ptrdiff_t last = -1;
  for (std::size_t i = 0; i < t.size(); ++i) {
    if (last >= 0 && t[i] == t[static_cast<std::size_t>(last)]) {
      why[i] = "duplicate timestamp " + std::to_string(t[i]) + " (also on line " + std::to_string(line[static_cast<std::size_t>(last)]) + ")";
    } else if (last >= 0 && t[i] < t[static_cast<std::size_t>(last)]) {
      why[i] = "timestamp " + std::to_string(t[i]) + " goes backwards (line " + std::to_string(line[static_cast<std::size_t>(last)]) + " has " +
               std::to_string(t[static_cast<std::size_t>(last)]) + ")";
    } else if (i + 1 < t.size() && t[i] > t[i + 1] && (last < 0 || t[i + 1] > t[static_cast<std::size_t>(last)])) {
      why[i] = "timestamp " + std::to_string(t[i]) + " is after the next row's (line " + std::to_string(line[i + 1]) + " has " +
               std::to_string(t[i + 1]) + ")";
    } else {
      last = static_cast<std::ptrdiff_t>(i);
    }
  }
  return why;
}

/// cam*/data.csv: "t_ns,filename". Images are checked for existence, not decoded.
std::vector<ImageRecord> read_image_list(const fs::path& cam_dir, bool allow_missing, bool drop_unsorted, std::vector<DatasetWarning>* warnings) {
  const fs::path csv_path = cam_dir / "data.csv";
  const fs::path data_dir = cam_dir / "data";
  require_dir(data_dir);
  csv::LineReader r(csv_path);
  csv::MonotonicCheck mono;
  std::vector<ImageRecord> out;
  std::size_t missing = 0, unsorted = 0;
  std::string_view line;
  struct Row {
    int64_t t;
    std::string name;
    std::size_t line;
  };
  std::vector<Row> rows;
  while (r.next(&line)) {
    const auto f = r.split(line, ",", false);
    if (f.size() != 2) r.fail("expected 2 fields 't_ns,filename', found " + std::to_string(f.size()));
    const int64_t t = r.to_int64(f[0], "timestamp [ns]");
    if (f[1].empty()) r.fail("empty image file name");
    if (!drop_unsorted) mono(t, r);
    rows.push_back({t, std::string(f[1]), r.line_number()});
  }
  std::vector<std::string> why(rows.size());
  if (drop_unsorted) {
    std::vector<int64_t> ts;
    std::vector<std::size_t> ls;
    for (const Row& w : rows) ts.push_back(w.t), ls.push_back(w.line);
    why = unsorted_rows(ts, ls);
  }
  for (std::size_t i = 0; i < rows.size(); ++i) {
    if (!why[i].empty()) {
      if (++unsorted <= kListedRows) warnings->push_back({csv_path, rows[i].line, why[i] + ", image " + rows[i].name + " dropped"});
      continue;
    }
    ImageRecord rec;
    rec.t_ns = rows[i].t;
    rec.path = data_dir / rows[i].name;
    rec.csv_line = rows[i].line;
    std::error_code ec;
    if (!fs::is_regular_file(rec.path, ec)) {
      if (!allow_missing) throw IoError(csv_path, rows[i].line, "listed image " + rec.path.string() + " not found");
      ++missing;
      warnings->push_back({csv_path, rows[i].line, "listed image " + rec.path.filename().string() + " not found, frame dropped"});
      continue;
    }
    out.push_back(std::move(rec));
  }
  if (unsorted > kListedRows) warnings->push_back({csv_path, 0, std::to_string(unsorted) + " rows out of time order dropped in all"});
  if (out.empty()) throw IoError(csv_path, "no images listed");
  return out;
}

}  // namespace

std::string DatasetWarning::str() const { return IoError::format(file, line, message); }

std::vector<ImuSample> read_euroc_imu(const fs::path& csv_path, std::vector<DatasetWarning>* dropped) {
  csv::LineReader r(csv_path);
  csv::MonotonicCheck mono;
  std::vector<ImuSample> out;
  std::vector<std::size_t> lines;
  std::string_view line;
  static const char* names[] = {"w_x", "w_y", "w_z", "a_x", "a_y", "a_z"};
  while (r.next(&line)) {
    const auto f = r.split(line, ",", false);
    if (f.size() != 7) r.fail("expected 7 fields 't_ns, w_xyz [rad/s], a_xyz [m/s^2]', found " + std::to_string(f.size()));
    ImuSample s;
    s.t_ns = r.to_int64(f[0], "timestamp [ns]");
    if (!dropped) mono(s.t_ns, r);
    double v[6];
    for (int i = 0; i < 6; ++i) v[i] = r.to_double(f[static_cast<std::size_t>(i + 1)], names[i]);
    s.gyro_rad_s = Vec3(v[0], v[1], v[2]);
    s.accel_m_s2 = Vec3(v[3], v[4], v[5]);
    out.push_back(s);
    lines.push_back(r.line_number());
  }
  if (dropped) {
    std::vector<int64_t> ts;
    for (const ImuSample& s : out) ts.push_back(s.t_ns);
    const std::vector<std::string> why = unsorted_rows(ts, lines);
    std::vector<ImuSample> kept;
    std::size_t unsorted = 0;
    for (std::size_t i = 0; i < out.size(); ++i) {
      if (why[i].empty()) {
        kept.push_back(out[i]);
      } else if (++unsorted <= kListedRows) {
        dropped->push_back({csv_path, lines[i], why[i] + ", sample dropped"});
      }
    }
    if (unsorted > kListedRows) dropped->push_back({csv_path, 0, std::to_string(unsorted) + " samples out of time order dropped in all"});
    out = std::move(kept);
  }
  if (out.empty()) throw IoError(csv_path, "no IMU samples");
  return out;
}

EurocDataset EurocDataset::open(const fs::path& root, const EurocOptions& options) {
  EurocDataset ds;
  require_dir(root);
  std::error_code ec;
  ds.mav0_ = fs::is_directory(root / "mav0", ec) ? root / "mav0" : root;
  if (!fs::is_directory(ds.mav0_ / "cam0", ec)) throw IoError(ds.mav0_ / "cam0", "folder not found (is this an EuRoC ASL folder?)");
  for (int c = 0; c < 2; ++c) {
    const std::string name = "cam" + std::to_string(c);
    require_dir(ds.mav0_ / name);
    ds.cams_[c] = load_euroc_camera(ds.mav0_ / name / "sensor.yaml", name);
  }
  require_dir(ds.mav0_ / "imu0");
  ds.imu_calib_ = load_euroc_imu(ds.mav0_ / "imu0" / "sensor.yaml");

  // Images, then stereo association by a two-pointer merge on the sorted stamps.
  const auto list0 = read_image_list(ds.mav0_ / "cam0", options.allow_missing_images, options.drop_unsorted_rows, &ds.warnings_);
  const auto list1 = read_image_list(ds.mav0_ / "cam1", options.allow_missing_images, options.drop_unsorted_rows, &ds.warnings_);
  std::size_t i = 0, j = 0;
  while (i < list0.size() || j < list1.size()) {
    if (i < list0.size() && j < list1.size() && std::llabs(list0[i].t_ns - list1[j].t_ns) <= options.stereo_tolerance_ns) {
      ds.frames_.push_back({list0[i].t_ns, list0[i], list1[j]});
      ++i, ++j;
    } else if (j >= list1.size() || (i < list0.size() && list0[i].t_ns < list1[j].t_ns)) {
      ds.unmatched_[0].push_back(list0[i++]);
    } else {
      ds.unmatched_[1].push_back(list1[j++]);
    }
  }
  for (int c = 0; c < 2; ++c) {
    const std::string other = c == 0 ? "cam1" : "cam0";
    for (const auto& rec : ds.unmatched_[c]) {
      ds.warnings_.push_back({ds.mav0_ / ("cam" + std::to_string(c)) / "data.csv", rec.csv_line,
                              "image " + std::to_string(rec.t_ns) + " has no " + other + " partner"});
    }
  }
  if (ds.frames_.empty()) throw IoError(ds.mav0_, "no stereo pairs: cam0 and cam1 timestamps never coincide");

  // IMU, with gaps reported.
  const fs::path imu_csv = ds.mav0_ / "imu0" / "data.csv";
  ds.imu_ = read_euroc_imu(imu_csv, options.drop_unsorted_rows ? &ds.warnings_ : nullptr);
  const double period_ns = 1e9 / ds.imu_calib_.rate_hz;
  std::size_t listed = 0;
  for (std::size_t k = 1; k < ds.imu_.size(); ++k) {
    const int64_t gap = ds.imu_[k].t_ns - ds.imu_[k - 1].t_ns;
    if (static_cast<double>(gap) > options.imu_gap_periods * period_ns) {
      ++ds.imu_gaps_;
      if (listed++ < 10) {
        char msg[160];
        std::snprintf(msg, sizeof msg, "IMU gap of %.1f ms after t = %lld ns (%.1f nominal periods)",
                      static_cast<double>(gap) * 1e-6, static_cast<long long>(ds.imu_[k - 1].t_ns),
                      static_cast<double>(gap) / period_ns);
        ds.warnings_.push_back({imu_csv, 0, msg});
      }
    }
  }
  if (ds.imu_gaps_ > 0) {
    char msg[128];
    std::snprintf(msg, sizeof msg, "%zu IMU gap(s) longer than %g nominal periods", ds.imu_gaps_, options.imu_gap_periods);
    ds.warnings_.push_back({imu_csv, 0, msg});
  }

  const fs::path gt_csv = ds.mav0_ / "state_groundtruth_estimate0" / "data.csv";
  if (fs::exists(gt_csv)) {
    ds.groundtruth_ = read_euroc_groundtruth(gt_csv);
  } else if (options.require_groundtruth) {
    throw IoError(gt_csv, "file not found (ground truth required)");
  }
  return ds;
}

std::vector<ImuSample> EurocDataset::imu_between(int64_t t0_ns, int64_t t1_ns) const {
  auto by_t = [](const ImuSample& s, int64_t t) { return s.t_ns < t; };
  auto b = std::lower_bound(imu_.begin(), imu_.end(), t0_ns, by_t);
  if (b != imu_.begin() && (b == imu_.end() || b->t_ns > t0_ns)) --b;  // the last sample at or before t0
  auto e = std::lower_bound(b, imu_.end(), t1_ns, by_t);                 // the first at or after t1
  if (e != imu_.end()) ++e;
  return {b, e};
}

}  // namespace sulvio

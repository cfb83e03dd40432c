#include "sulvio/frontend/stereo_frontend.hpp"

#include <Eigen/SVD>
#include <algorithm>
#include <chrono>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>
#include <random>
#include <stdexcept>

#include "patch_refiner.hpp"
#include "write_image.hpp"
#include "sulvio/core/assert.hpp"
#include "sulvio/core/io_error.hpp"

namespace sulvio {
namespace {

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

cv::Mat wrap(const GrayImage& g) { return cv::Mat(g.height, g.width, CV_8UC1, const_cast<std::uint8_t*>(g.pixels.data())); }

/// Structure tensor of a (2r+1)^2 window of central differences at the integer pixel (x, y), mean
/// per pixel: returns the smaller eigenvalue, *grad the mean gradient magnitude, *max_eigen the
/// larger eigenvalue. The window is clamped to the image.
double min_eigen(const cv::Mat& im, int x, int y, int r, double* grad = nullptr, double* max_eigen = nullptr) {
  double a = 0, b = 0, c = 0, g = 0;
  int n = 0;
  const int x0 = std::max(1, x - r), x1 = std::min(im.cols - 2, x + r), y0 = std::max(1, y - r), y1 = std::min(im.rows - 2, y + r);
  for (int v = y0; v <= y1; ++v) {
    const std::uint8_t* row = im.ptr<std::uint8_t>(v);
    const std::uint8_t* up = im.ptr<std::uint8_t>(v - 1);
    const std::uint8_t* down = im.ptr<std::uint8_t>(v + 1);
    for (int u = x0; u <= x1; ++u) {
      const double gx = 0.5 * (row[u + 1] - row[u - 1]), gy = 0.5 * (down[u] - up[u]);
      a += gx * gx, b += gx * gy, c += gy * gy;
      g += std::sqrt(gx * gx + gy * gy);
      ++n;
    }
  }
  if (n == 0) {
    if (grad) *grad = 0.0;
    if (max_eigen) *max_eigen = 0.0;
    return 0.0;
  }
  a /= n, b /= n, c /= n;
  if (grad) *grad = g / n;
  const double half_gap = std::sqrt(0.25 * (a - c) * (a - c) + b * b);
  if (max_eigen) *max_eigen = 0.5 * (a + c) + half_gap;
  return 0.5 * (a + c) - half_gap;
}

/// Distance (normalized image units) of x2 to the epipolar line l = E x1, both homogeneous.
double epipolar_distance(const Mat3& E, const Vec3& x1, const Vec3& x2) {
  const Vec3 l = E * x1;
  const double n = std::hypot(l.x(), l.y());
  return n > 0.0 ? std::abs(x2.dot(l)) / n : std::numeric_limits<double>::infinity();
}

/// The border of every pyramid level, px: the larger of the two KLT windows.
int pyramid_border(const FrontendOptions& o) { return std::max(o.klt_window, o.stereo_klt_window); }

/// The KLT pyramid of an image, with derivatives; its borders fit the larger of the two KLT windows.
/// Returns the levels built (fewer than asked for small images).
int build_pyramid(const cv::Mat& im, const FrontendOptions& o, std::vector<cv::Mat>* pyr) {
  const int w = pyramid_border(o);
  return cv::buildOpticalFlowPyramid(im, *pyr, cv::Size(w, w), o.pyramid_levels, true);
}

/// The stereo KLT's pyramid of high-passed images: every level of the image's pyramid minus its own
/// mean over a box of `box` px of that level, around mid-grey (the difference clipped to -128..+127 DN).
/// Filtering each level, rather than taking the pyramid of the filtered base image, keeps the coarse
/// levels' texture: a 31 px box at the base is 8 px at level 2, less than the KLT window there, and
/// that pyramid's coarse levels came out nearly flat (on 40 simulated easy frames right-to-left
/// failures rose from 12.7 to 35.7 per frame; per level 13.0). No derivatives (the KLT computes them); borders as
/// build_pyramid's. Returns the levels built above the base.
int build_highpass_pyramid(const cv::Mat& im, int box, const FrontendOptions& o, std::vector<cv::Mat>* pyr) {
  const int w = pyramid_border(o);
  pyr->clear();
  cv::Mat level = im;
  for (int l = 0;; ++l) {
    cv::Mat mean, diff, out, padded;
    cv::boxFilter(level, mean, CV_16S, cv::Size(box, box));
    cv::subtract(level, mean, diff, cv::noArray(), CV_16S);
    diff.convertTo(out, CV_8U, 1.0, 128.0);
    cv::copyMakeBorder(out, padded, w, w, w, w, cv::BORDER_REFLECT_101);
    pyr->push_back(padded(cv::Rect(w, w, level.cols, level.rows)));
    if (l == o.pyramid_levels || (level.cols + 1) / 2 <= w || (level.rows + 1) / 2 <= w) return l;
    cv::Mat down;
    cv::pyrDown(level, down);
    level = down;
  }
}

/// The upper of the two middle values of v (reordered); v not empty.
template <typename T>
T upper_median(std::vector<T>* v) {
  const auto mid = v->begin() + static_cast<std::ptrdiff_t>(v->size() / 2);
  std::nth_element(v->begin(), mid, v->end());
  return *mid;
}

/// The brightness change cur / prev over the tracks that passed KLT's checks (passed[i]): the median
/// of their 7 x 7 patches' mean ratios (patches away from black and clipping, 20-235 DN), and the
/// median absolute deviation of their logs from it; 0 with fewer than 20 such tracks.
double exposure_ratio(const cv::Mat& prev_im, const cv::Mat& cur_im, const std::vector<cv::Point2f>& prev, const std::vector<cv::Point2f>& next,
                      const std::vector<char>& passed, double* mad_log) {
  constexpr int r = 3;
  auto patch_mean = [](const cv::Mat& im, cv::Point2f p, double* m) {
    const int x = static_cast<int>(std::lround(p.x)), y = static_cast<int>(std::lround(p.y));
    if (x < r || y < r || x + r >= im.cols || y + r >= im.rows) return false;
    *m = cv::mean(im(cv::Rect(x - r, y - r, 2 * r + 1, 2 * r + 1)))[0];
    return *m > 20.0 && *m < 235.0;
  };
  std::vector<double> lr;
  for (std::size_t i = 0; i < prev.size(); ++i) {
    double a = 0.0, b = 0.0;
    if (passed[i] && patch_mean(prev_im, prev[i], &a) && patch_mean(cur_im, next[i], &b)) lr.push_back(std::log(b / a));
  }
  if (lr.size() < 20) return 0.0;
  const double med = upper_median(&lr);
  for (double& x : lr) x = std::abs(x - med);
  *mad_log = upper_median(&lr);
  return std::exp(med);
}

}  // namespace

bool FrontendOptions::is_valid(std::string* why) const {
  auto fail = [&](const char* m) {
    if (why) *why = m;
    return false;
  };
  if (target_features < 1) return fail("target_features must be >= 1");
  if (grid_cols < 1 || grid_rows < 1) return fail("grid must have at least one cell");
  if (!(min_distance_px >= 0.0)) return fail("min_distance_px must be >= 0");
  if (klt_window < 5 || klt_window % 2 == 0) return fail("klt_window must be odd and >= 5");
  if (stereo_klt_window < 5 || stereo_klt_window % 2 == 0) return fail("stereo_klt_window must be odd and >= 5");
  if (pyramid_levels < 0 || pyramid_levels > 6) return fail("pyramid_levels must be in 0..6");
  if (!(max_fb_error_px > 0.0) || !(ransac_threshold_px > 0.0) || !(stereo_max_epipolar_px > 0.0)) return fail("thresholds must be positive");
  if (!(ransac_confidence > 0.0 && ransac_confidence < 1.0)) return fail("ransac_confidence must be in (0, 1)");
  if (!(stereo_min_depth_m > 0.0 && stereo_max_depth_m > stereo_min_depth_m)) return fail("bad stereo depth range");
  if (border_px < 1) return fail("border_px must be >= 1");
  if (detection_candidates < 1) return fail("detection_candidates must be >= 1");
  if (!(min_corner_ratio >= 0.0 && min_corner_ratio < 1.0)) return fail("min_corner_ratio must be in [0, 1)");
  if (!(temporal_gain_min_change >= 0.0 && temporal_gain_min_change < 0.5)) return fail("temporal_gain_min_change must be in [0, 0.5)");
  if (!(stereo_guess_radius_px >= 0.0) || stereo_guess_min_neighbours < 1) return fail("stereo_guess_radius_px must be >= 0, stereo_guess_min_neighbours >= 1");
  if (stereo_highpass_px < 0 || (stereo_highpass_px > 0 && (stereo_highpass_px < 3 || stereo_highpass_px % 2 == 0)))
    return fail("stereo_highpass_px must be 0 (off) or odd and >= 3");
  return true;
}

void set_frontend_threads(int threads) { cv::setNumThreads(threads); }

struct StereoFrontend::State {
  CameraCalibration cam0, cam1;
  Mat3 R_c1_c0;
  Vec3 t_c1_c0;
  Mat3 E_c1_c0;  ///< essential matrix: x1' E x0 = 0
  double f0 = 1.0, f1 = 1.0;  ///< pixels per normalized unit (for thresholds)
  cv::Ptr<cv::CLAHE> clahe;

  struct Track {
    std::uint64_t id = 0;  // a detection candidate gets its id in select_candidates()
    cv::Point2f px0;
    // Affine reference patch (patch_refiner.hpp): null until anchored.
    std::shared_ptr<const detail::PatchTemplate> patch;
    Eigen::Matrix2d A = Eigen::Matrix2d::Identity();
    double alpha = 0.0, beta = 0.0;
    int ref_age = 0;
    bool stereo = false;
    cv::Point2f px1;
    int age = 0;
    double detector_score = 0.0;
    int level = 0;
  };
  bool has_prev = false;
  std::vector<cv::Mat> prev_pyr;
  std::vector<Track> tracks;
  std::uint64_t next_id = 1;

  // The last frame's images: last0 (after equalization, as prev_pyr) for the temporal KLT's exposure
  // compensation, both for the debug image.
  cv::Mat last0, last1;
  std::vector<cv::Point2f> last_prev_px;  ///< per current feature: previous position (NaN if new)
  FrameRecord last;

  Vec2 undistort(const CameraModel& m, const cv::Point2f& p) const {
    Vec2 xy;
    if (!m.undistort_normalized(Vec2(p.x, p.y), &xy)) return Vec2(std::nan(""), std::nan(""));
    return xy;
  }

  /// The images of one stereo frame, preprocessed, with their pyramids.
  struct Frame {
    cv::Mat im0, im1;
    std::vector<cv::Mat> pyr0, pyr1;
    std::vector<cv::Mat> pyr0_stereo;  ///< cam0 high-passed for the stereo KLT (stereo_highpass_px); empty: pyr0
    int levels0 = 0;  ///< levels of pyr0 (fewer than asked for small images)
    const std::vector<cv::Mat>& stereo0() const { return pyr0_stereo.empty() ? pyr0 : pyr0_stereo; }
    detail::ImageView view0() const { return {im0.ptr<std::uint8_t>(0), im0.cols, im0.rows, im0.step[0]}; }
  };
  /// A feature of the frame being processed: a tracked one or a detection candidate.
  struct Current {
    Track track;
    cv::Point2f prev_px;
    bool is_new;
    double klt_residual = 0.0, fb_error = 0.0;
    bool drop = false;
    int cell = -1;  ///< for a detection candidate: its grid cell (-1: a tracked feature)
    int rank = 0;   ///< candidate order within the cell (by corner strength)
  };
  /// The stereo stage's result per feature.
  enum Failure : char { kMatched, kLost, kLeftRight, kEpipolar, kDepth };
  struct Stereo {
    std::vector<char> matched;
    std::vector<cv::Point2f> right;
    std::vector<double> epi;  ///< the epipolar distance, px in cam1, wherever that check was reached
    std::vector<char> why;  ///< Failure
  };

  bool inside(const cv::Point2f& p, const CameraModel& m, double border) const {
    return p.x >= border && p.y >= border && p.x <= m.width() - 1 - border && p.y <= m.height() - 1 - border;
  }

  // The stages of process(), in order (docs/frontend.md, "Pipeline").
  Frame prepare(const GrayImage& image0, const GrayImage& image1, const FrontendOptions& o) const;
  void track_temporal(const Frame& f, const std::optional<Mat3>& R_prev_cur, const FrontendOptions& o, std::vector<Current>* cur,
                      FrameRecord* rec) const;
  void refine_against_references(const Frame& f, const FrontendOptions& o, std::vector<Current>* cur, FrameRecord* rec) const;
  void reject_by_ransac(const std::optional<Mat3>& R_prev_cur, const FrontendOptions& o, std::vector<Current>* cur, FrameRecord* rec) const;
  /// Appends the candidates; returns how many each grid cell wants.
  std::vector<int> detect(const Frame& f, const FrontendOptions& o, std::vector<Current>* cur) const;
  Stereo match_stereo(const Frame& f, const FrontendOptions& o, const std::vector<Current>& cur) const;
  void select_candidates(const std::vector<int>& cell_want, std::vector<Current>* cur, Stereo* st, FrameRecord* rec);
  void emit(const Frame& f, const FrontendOptions& o, const std::vector<Current>& cur, const Stereo& st, FrameRecord* rec);
};

namespace {

/// 2-point RANSAC on the translation direction given the rotation (Kneip et al. 2011), with a
/// zero-translation hypothesis for pure rotation: inlier flags of the bearing pairs (x1 previous, x2
/// current, homogeneous normalized), thr in normalized units.
std::vector<char> two_point_gyro_inliers(const Mat3& R_prev_cur, const std::vector<Vec3>& x1, const std::vector<Vec3>& x2, const std::vector<char>& ok,
                                         double thr, const FrontendOptions& o) {
  const std::size_t n_pts = x1.size();
  std::vector<char> inlier(n_pts, 1);
  const Mat3 R_cur_prev = R_prev_cur.transpose();
  std::vector<Vec3> n(n_pts);
  for (std::size_t i = 0; i < n_pts; ++i) n[i] = (R_cur_prev * x1[i]).cross(x2[i]);
  auto count = [&](const Vec3& t, std::vector<char>* mask) {
    const Mat3 E = hat(t) * R_cur_prev;
    std::size_t c = 0;
    for (std::size_t i = 0; i < n_pts; ++i) {
      const bool in = ok[i] && epipolar_distance(E, x1[i], x2[i]) < thr;
      if (mask) (*mask)[i] = in;
      c += in;
    }
    return c;
  };
  // Pure rotation explains every correct match whatever t is; a zero t hypothesis measures
  // the distance to the rotated point instead.
  auto count_rotation = [&](std::vector<char>* mask) {
    std::size_t c = 0;
    for (std::size_t i = 0; i < n_pts; ++i) {
      const Vec3 r = R_cur_prev * x1[i];
      const bool in = ok[i] && (r.hnormalized() - x2[i].hnormalized()).norm() < thr;
      if (mask) (*mask)[i] = in;
      c += in;
    }
    return c;
  };
  std::size_t best = count_rotation(&inlier);
  std::mt19937_64 rng(o.ransac_seed);
  std::uniform_int_distribution<std::size_t> pick(0, n_pts - 1);
  int iterations = o.ransac_max_iterations;
  for (int it = 0; it < iterations; ++it) {
    const std::size_t a = pick(rng), b = pick(rng);
    if (a == b || !ok[a] || !ok[b]) continue;
    Vec3 t = n[a].cross(n[b]);
    if (t.norm() < 1e-12) continue;
    t.normalize();
    const std::size_t c = count(t, nullptr);
    if (c > best) {
      best = c;
      count(t, &inlier);
      const double w = static_cast<double>(c) / static_cast<double>(n_pts);
      const double need = std::log(1.0 - o.ransac_confidence) / std::log(std::max(1e-12, 1.0 - w * w));
      iterations = std::min(o.ransac_max_iterations, static_cast<int>(std::ceil(need)));
    }
  }
  return inlier;
}

/// 5-point essential-matrix RANSAC (OpenCV) over the usable pairs; the others stay inliers, and so do
/// all when the estimate degenerates (keep rather than drop all).
std::vector<char> essential_inliers(const std::vector<Vec3>& x1, const std::vector<Vec3>& x2, const std::vector<char>& ok, double thr,
                                    const FrontendOptions& o) {
  std::vector<char> inlier(x1.size(), 1);
  std::vector<cv::Point2d> p1, p2;
  std::vector<std::size_t> idx;
  for (std::size_t i = 0; i < x1.size(); ++i)
    if (ok[i]) {
      p1.emplace_back(x1[i].x(), x1[i].y());
      p2.emplace_back(x2[i].x(), x2[i].y());
      idx.push_back(i);
    }
  if (p1.size() >= 5) {
    std::fill(inlier.begin(), inlier.end(), 0);
    cv::Mat mask;
    const cv::Mat E = cv::findEssentialMat(p1, p2, cv::Mat::eye(3, 3, CV_64F), cv::RANSAC, o.ransac_confidence, thr, mask);
    if (!E.empty() && mask.total() == p1.size()) {
      for (std::size_t k = 0; k < idx.size(); ++k) inlier[idx[k]] = mask.at<uchar>(static_cast<int>(k)) != 0;
    } else {
      for (std::size_t k = 0; k < idx.size(); ++k) inlier[idx[k]] = 1;
    }
  }
  return inlier;
}

}  // namespace

StereoFrontend::StereoFrontend(const CameraCalibration& cam0, const CameraCalibration& cam1, const FrontendOptions& options)
    : opt_(options), state_(std::make_unique<State>()) {
  std::string why;
  if (!opt_.is_valid(&why)) throw std::invalid_argument("invalid frontend options: " + why);
  SULVIO_ASSERT(cam0.model && cam1.model, "calibration without a camera model");
  state_->cam0 = cam0;
  state_->cam1 = cam1;
  const SE3 T_c1_c0 = cam1.T_b_c.inverse() * cam0.T_b_c;
  state_->R_c1_c0 = T_c1_c0.so3().matrix();
  state_->t_c1_c0 = T_c1_c0.translation();
  state_->E_c1_c0 = hat(state_->t_c1_c0) * state_->R_c1_c0;
  // Pixels per normalized unit: the Jacobian of the projection at the principal ray.
  Eigen::Matrix<double, 2, 3> J;
  Vec2 uv;
  cam0.model->project(Vec3(0, 0, 1), &uv, &J);
  state_->f0 = std::sqrt(std::abs(J(0, 0) * J(1, 1)));
  cam1.model->project(Vec3(0, 0, 1), &uv, &J);
  state_->f1 = std::sqrt(std::abs(J(0, 0) * J(1, 1)));
  if (opt_.equalization == FrontendOptions::Equalization::kClahe) state_->clahe = cv::createCLAHE(opt_.clahe_clip, cv::Size(8, 8));
}

StereoFrontend::~StereoFrontend() = default;
StereoFrontend::StereoFrontend(StereoFrontend&&) noexcept = default;
StereoFrontend& StereoFrontend::operator=(StereoFrontend&&) noexcept = default;

void StereoFrontend::reset() {
  state_->has_prev = false;
  state_->tracks.clear();
  state_->prev_pyr.clear();
}

FrameRecord StereoFrontend::process(int64_t t_ns, const GrayImage& image0, const GrayImage& image1, const std::optional<Mat3>& R_prev_cur) {
  State& s = *state_;
  const auto t_start = Clock::now();
  FrameRecord rec;
  rec.t_ns = t_ns;
  SULVIO_ASSERT(image0.width == s.cam0.model->width() && image0.height == s.cam0.model->height() && image1.width == s.cam1.model->width() &&
                    image1.height == s.cam1.model->height(),
                "image size differs from the calibration");
  auto t0 = Clock::now();
  State::Frame f = s.prepare(image0, image1, opt_);
  rec.timings.pyramid_ms = ms_since(t0);

  t0 = Clock::now();
  std::vector<State::Current> cur;
  s.track_temporal(f, R_prev_cur, opt_, &cur, &rec);
  if (opt_.reference_refinement) s.refine_against_references(f, opt_, &cur, &rec);
  rec.timings.temporal_ms = ms_since(t0);

  t0 = Clock::now();
  s.reject_by_ransac(R_prev_cur, opt_, &cur, &rec);
  rec.tracked = cur.size();
  rec.timings.ransac_ms = ms_since(t0);

  t0 = Clock::now();
  const std::vector<int> cell_want = s.detect(f, opt_, &cur);
  rec.timings.detect_ms = ms_since(t0);

  t0 = Clock::now();
  State::Stereo st = s.match_stereo(f, opt_, cur);
  s.select_candidates(cell_want, &cur, &st, &rec);
  rec.timings.stereo_ms = ms_since(t0);

  t0 = Clock::now();
  s.emit(f, opt_, cur, st, &rec);
  s.prev_pyr = std::move(f.pyr0);
  s.has_prev = true;
  rec.timings.signals_ms = ms_since(t0);
  rec.timings.total_ms = ms_since(t_start);
  s.last0 = f.im0.clone();
  s.last1 = f.im1.clone();
  s.last = rec;
  return rec;
}

/// Optional equalization, the pyramids, and cam1's gain compensated to cam0's mean and spread.
StereoFrontend::State::Frame StereoFrontend::State::prepare(const GrayImage& image0, const GrayImage& image1, const FrontendOptions& o) const {
  Frame f;
  f.im0 = wrap(image0), f.im1 = wrap(image1);
  if (o.equalization == FrontendOptions::Equalization::kHistogram) {
    cv::Mat a, b;
    cv::equalizeHist(f.im0, a);
    cv::equalizeHist(f.im1, b);
    f.im0 = a, f.im1 = b;
  } else if (o.equalization == FrontendOptions::Equalization::kClahe) {
    cv::Mat a, b;
    clahe->apply(f.im0, a);
    clahe->apply(f.im1, b);
    f.im0 = a, f.im1 = b;
  }
  f.levels0 = build_pyramid(f.im0, o, &f.pyr0);  // may be fewer for small images
  if (o.stereo_gain_compensation) {
    cv::Scalar m0, s0, m1, s1;
    cv::meanStdDev(f.im0, m0, s0);
    cv::meanStdDev(f.im1, m1, s1);
    if (s1[0] > 1e-3) {
      const double gain = s0[0] / s1[0];
      cv::Mat adjusted;
      f.im1.convertTo(adjusted, CV_8U, gain, m0[0] - gain * m1[0]);
      f.im1 = adjusted;
    }
  }
  if (o.stereo_highpass_px > 0) {
    build_highpass_pyramid(f.im0, o.stereo_highpass_px, o, &f.pyr0_stereo);
    build_highpass_pyramid(f.im1, o.stereo_highpass_px, o, &f.pyr1);
  } else {
    build_pyramid(f.im1, o, &f.pyr1);
  }
  return f;
}

/// Temporal KLT from the previous frame (seeded by the gyro rotation when given) with the
/// forward-backward check.
void StereoFrontend::State::track_temporal(const Frame& f, const std::optional<Mat3>& R_prev_cur, const FrontendOptions& o, std::vector<Current>* cur,
                                           FrameRecord* rec) const {
  if (!has_prev || tracks.empty()) return;
  const CameraModel& m0 = *cam0.model;
  const cv::Size win(o.klt_window, o.klt_window);
  const cv::TermCriteria crit(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, o.klt_iterations, o.klt_epsilon);
  std::vector<cv::Point2f> prev, next, back;
  for (const auto& tr : tracks) prev.push_back(tr.px0);
  next = prev;
  int flags = 0;
  if (R_prev_cur) {
    // Rotate the previous bearings into the current frame: b_cur = R_prev_cur' b_prev.
    const Mat3 Rt = R_prev_cur->transpose();
    for (std::size_t i = 0; i < prev.size(); ++i) {
      Vec3 b;
      Vec2 uv;
      if (m0.unproject(Vec2(prev[i].x, prev[i].y), &b) && m0.project(Rt * b, &uv) && m0.in_image(uv))
        next[i] = cv::Point2f(static_cast<float>(uv.x()), static_cast<float>(uv.y()));
    }
    flags = cv::OPTFLOW_USE_INITIAL_FLOW;
  }
  std::vector<uchar> st, st_back;
  std::vector<float> err, err_back;
  const std::vector<cv::Mat>* from = &prev_pyr;
  const std::vector<cv::Point2f> guess = next;
  auto klt = [&] {
    next = guess;
    cv::calcOpticalFlowPyrLK(*from, f.pyr0, prev, next, st, err, win, o.pyramid_levels, crit, flags);
    back = prev;
    cv::calcOpticalFlowPyrLK(f.pyr0, *from, next, back, st_back, err_back, win, o.pyramid_levels, crit, cv::OPTFLOW_USE_INITIAL_FLOW);
  };
  // Whether track i passed KLT and the forward-backward check (in the last pass run).
  auto fb_error = [&](std::size_t i) { return std::hypot(back[i].x - prev[i].x, back[i].y - prev[i].y); };
  auto passed = [&](std::size_t i) { return st[i] && st_back[i] && fb_error(i) <= o.max_fb_error_px; };
  klt();
  // An exposure step (EuRoC's auto-exposure: 1.4-1.9% at once) breaks KLT's brightness constancy:
  // the real V1_01 frames lost 40 of 200 tracks at one step, 26 by the KLT checks and 13 by the
  // reference alignment after. The change is measured on the tracks that passed, as the median ratio
  // of their patches' means at both ends; beyond temporal_gain_min_change and the patches' own
  // spread, the previous image is scaled by it and KLT runs again (its residuals are then against the
  // scaled image). The second pass is kept whole, not compared with the first.
  std::vector<cv::Mat> scaled_pyr;
  if (o.temporal_gain_compensation && !last0.empty()) {
    // An exposure change moves every patch alike: it must also exceed the patches' own spread (under
    // fast motion, vignetting and content move single patches by 1-2%, their median by up to 1%).
    std::vector<char> ok(prev.size());
    for (std::size_t i = 0; i < prev.size(); ++i) ok[i] = passed(i);
    double mad = 0.0;
    const double g = exposure_ratio(last0, f.im0, prev, next, ok, &mad);
    if (g > 0.0 && std::abs(std::log(g)) >= std::max(o.temporal_gain_min_change, mad)) {
      cv::Mat scaled;
      last0.convertTo(scaled, CV_8U, g, 0.0);
      build_pyramid(scaled, o, &scaled_pyr);
      from = &scaled_pyr;
      rec->temporal_gain = g;
      klt();
    }
  }
  for (std::size_t i = 0; i < prev.size(); ++i) {
    if (!passed(i) || !inside(next[i], m0, o.border_px)) {
      ++rec->rejected_fb;
      continue;
    }
    Current c;
    c.track = tracks[i];
    c.track.px0 = next[i];
    c.track.age += 1;
    c.prev_px = prev[i];
    c.is_new = false;
    c.klt_residual = err[i];
    c.fb_error = fb_error(i);
    cur->push_back(c);
  }
}

/// Against drift: each tracked feature aligned with its reference patch (affine warp, gain, bias),
/// started from the frame-to-frame result; an implausible alignment drops the track (or re-anchors
/// it, by option).
void StereoFrontend::State::refine_against_references(const Frame& f, const FrontendOptions& o, std::vector<Current>* cur, FrameRecord* rec) const {
  const detail::ImageView view = f.view0();
  for (Current& c : *cur) {
    Track& tr = c.track;
    if (!tr.patch) continue;
    const auto r = tr.patch->align(view, tr.A, Eigen::Vector2d(tr.px0.x, tr.px0.y), tr.alpha, tr.beta, 6, 0.01);
    const Eigen::Vector2d shift = r.t - Eigen::Vector2d(tr.px0.x, tr.px0.y);
    const Eigen::JacobiSVD<Eigen::Matrix2d> svd(r.A);
    const bool plausible = r.ok && shift.norm() < o.refinement_max_shift_px && r.rms < o.refinement_max_rms_dn && svd.singularValues()(1) > 0.67 &&
                           svd.singularValues()(0) < 1.5 && inside(cv::Point2f(static_cast<float>(r.t.x()), static_cast<float>(r.t.y())), *cam0.model, o.border_px);
    if (plausible) {
      tr.px0 = cv::Point2f(static_cast<float>(r.t.x()), static_cast<float>(r.t.y()));
      tr.A = r.A;
      tr.alpha = r.alpha;
      tr.beta = r.beta;
    } else if (o.drop_on_refinement_failure) {
      c.drop = true;  // the patch changed beyond an affine warp: typically a corner made by an occlusion
    } else {
      tr.patch.reset();  // re-anchored in emit(), at the frame-to-frame position
    }
  }
  std::vector<Current> kept;
  for (Current& c : *cur)
    if (!c.drop) kept.push_back(std::move(c));
  rec->rejected_refinement = cur->size() - kept.size();
  cur->swap(kept);
}

/// RANSAC on the tracked features: 2-point given the gyro rotation, 5-point essential without one
/// (kAuto), or as the options say.
void StereoFrontend::State::reject_by_ransac(const std::optional<Mat3>& R_prev_cur, const FrontendOptions& o, std::vector<Current>* cur,
                                             FrameRecord* rec) const {
  RansacModel model = o.ransac;
  if (model == RansacModel::kAuto || model == RansacModel::kTwoPointGyro) model = R_prev_cur ? RansacModel::kTwoPointGyro : RansacModel::kEssential5pt;
  if (model == RansacModel::kNone || cur->size() < 8) return;
  const CameraModel& m0 = *cam0.model;
  std::vector<Vec3> x1(cur->size()), x2(cur->size());
  std::vector<char> ok(cur->size(), 1);
  for (std::size_t i = 0; i < cur->size(); ++i) {
    const Vec2 a = undistort(m0, (*cur)[i].prev_px), b = undistort(m0, (*cur)[i].track.px0);
    x1[i] = a.homogeneous(), x2[i] = b.homogeneous();
    ok[i] = a.allFinite() && b.allFinite();
  }
  const double thr = o.ransac_threshold_px / f0;
  std::vector<char> inlier(cur->size(), 1);
  if (model == RansacModel::kTwoPointGyro && R_prev_cur)
    inlier = two_point_gyro_inliers(*R_prev_cur, x1, x2, ok, thr, o);
  else if (model == RansacModel::kEssential5pt)
    inlier = essential_inliers(x1, x2, ok, thr, o);
  std::vector<Current> kept;
  for (std::size_t i = 0; i < cur->size(); ++i)
    if (inlier[i]) kept.push_back((*cur)[i]);
  rec->rejected_ransac = cur->size() - kept.size();
  cur->swap(kept);
}

/// Shi-Tomasi detection in the grid cells that lack features, emptiest first; each cell proposes
/// more candidates than it wants (select_candidates() keeps the stereo-matched ones first).
std::vector<int> StereoFrontend::State::detect(const Frame& f, const FrontendOptions& o, std::vector<Current>* cur) const {
  const CameraModel& m0 = *cam0.model;
  const int W = m0.width(), H = m0.height();
  const int cells = o.grid_cols * o.grid_rows;
  const int cap = (o.target_features + cells - 1) / cells;
  std::vector<int> cell_want;
  if (static_cast<int>(cur->size()) >= o.target_features) return cell_want;
  std::vector<int> count(static_cast<std::size_t>(cells), 0);
  cv::Mat mask(H, W, CV_8UC1, cv::Scalar(255));
  auto cell_of = [&](const cv::Point2f& p) {
    const int cx = std::clamp(static_cast<int>(p.x * o.grid_cols / W), 0, o.grid_cols - 1);
    const int cy = std::clamp(static_cast<int>(p.y * o.grid_rows / H), 0, o.grid_rows - 1);
    return cy * o.grid_cols + cx;
  };
  for (const Current& c : *cur) {
    ++count[static_cast<std::size_t>(cell_of(c.track.px0))];
    cv::circle(mask, c.track.px0, static_cast<int>(o.min_distance_px), cv::Scalar(0), -1);
  }
  int total = static_cast<int>(cur->size());
  // Cells in order of need, so that the emptiest are filled first.
  std::vector<int> order(static_cast<std::size_t>(cells));
  for (int k = 0; k < cells; ++k) order[static_cast<std::size_t>(k)] = k;
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return count[static_cast<std::size_t>(a)] < count[static_cast<std::size_t>(b)]; });
  cell_want.assign(static_cast<std::size_t>(cells), 0);
  for (int k : order) {
    const int want = std::min(cap - count[static_cast<std::size_t>(k)], o.target_features - total);
    if (want <= 0) continue;
    cell_want[static_cast<std::size_t>(k)] = want;
    const int cx = k % o.grid_cols, cy = k / o.grid_cols;
    const int x0 = std::max(o.border_px, cx * W / o.grid_cols), x1 = std::min(W - o.border_px, (cx + 1) * W / o.grid_cols);
    const int y0 = std::max(o.border_px, cy * H / o.grid_rows), y1 = std::min(H - o.border_px, (cy + 1) * H / o.grid_rows);
    if (x1 - x0 < 8 || y1 - y0 < 8) continue;
    const cv::Rect roi(x0, y0, x1 - x0, y1 - y0);
    std::vector<cv::Point2f> corners;
    cv::goodFeaturesToTrack(f.im0(roi), corners, want * o.detection_candidates, o.quality_level, o.min_distance_px, mask(roi), 3, false);
    int rank = 0, kept_in_cell = 0;
    for (cv::Point2f p : corners) {
      p.x += static_cast<float>(x0);
      p.y += static_cast<float>(y0);
      double strongest = 0.0;
      const double score = min_eigen(f.im0, static_cast<int>(p.x), static_cast<int>(p.y), 3, nullptr, &strongest);
      if (score < o.min_detector_score || score < o.min_corner_ratio * strongest) continue;
      Current c;
      c.cell = k;
      c.rank = rank++;
      c.track.px0 = p;
      c.track.age = 0;
      c.track.detector_score = score;
      // Characteristic scale: the level whose 7x7 window sees the strongest corner.
      double best = -1.0;
      for (int l = 0; l <= f.levels0; ++l) {
        const cv::Mat& level = f.pyr0[static_cast<std::size_t>(2 * l)];
        const double sc = static_cast<double>(1 << l);
        const double e = min_eigen(level, static_cast<int>(p.x / sc), static_cast<int>(p.y / sc), 3);
        if (e > best) best = e, c.track.level = l;
      }
      c.prev_px = cv::Point2f(std::nanf(""), std::nanf(""));
      c.is_new = true;
      cur->push_back(c);
      cv::circle(mask, p, static_cast<int>(o.min_distance_px), cv::Scalar(0), -1);
      if (kept_in_cell++ < want) ++total;
    }
  }
  return cell_want;
}

/// Stereo: KLT into cam1 from the feature's last disparity, else its stereo-matched neighbours'
/// median disparity, else a default depth through T_c1_c0; then the right-to-left, epipolar and
/// depth checks.
StereoFrontend::State::Stereo StereoFrontend::State::match_stereo(const Frame& f, const FrontendOptions& o, const std::vector<Current>& cur) const {
  const CameraModel& m0 = *cam0.model;
  const CameraModel& m1 = *cam1.model;
  Stereo st;
  st.matched.assign(cur.size(), 0);
  st.right.resize(cur.size());
  st.epi.assign(cur.size(), std::nan(""));
  st.why.assign(cur.size(), kLost);
  if (cur.empty()) return st;
  std::vector<cv::Point2f>& right = st.right;
  std::vector<cv::Point2f> left(cur.size());
  // The features with a disparity of their own: tracked, stereo-matched in the last frame.
  std::vector<std::size_t> own;
  for (std::size_t i = 0; i < cur.size(); ++i) {
    left[i] = cur[i].track.px0;
    const Track& tr = cur[i].track;
    if (!cur[i].is_new && tr.stereo) {
      right[i] = tr.px1 + (tr.px0 - cur[i].prev_px);  // last disparity, moved with the left point
      own.push_back(i);
    }
  }
  const double r2 = o.stereo_guess_radius_px * o.stereo_guess_radius_px;
  std::vector<float> dx, dy;
  for (std::size_t i = 0; i < cur.size(); ++i) {
    const Track& tr = cur[i].track;
    if (!cur[i].is_new && tr.stereo) continue;
    // A tracked feature without a disparity of its own: the median disparity of the neighbours that
    // have one (the surface around it is likely at about its depth). A new feature, or one with fewer
    // than stereo_guess_min_neighbours that close: the default depth. (New features seeded from their
    // neighbours too, 800 frames of preset euroc: MH_01 1.3 fewer stereo matches per frame and stereo
    // outliers against the truth 1.73% -> 1.82%; V2_01 0.6 more matches, outliers the same.)
    dx.clear(), dy.clear();
    if (r2 > 0.0 && !cur[i].is_new)
      for (std::size_t j : own) {
        const float ex = left[j].x - left[i].x, ey = left[j].y - left[i].y;
        if (ex * ex + ey * ey > r2) continue;
        dx.push_back(right[j].x - left[j].x);
        dy.push_back(right[j].y - left[j].y);
      }
    if (static_cast<int>(dx.size()) >= o.stereo_guess_min_neighbours) {
      right[i] = left[i] + cv::Point2f(upper_median(&dx), upper_median(&dy));
      continue;
    }
    Vec3 b;
    Vec2 uv;
    right[i] = left[i];
    if (m0.unproject(Vec2(left[i].x, left[i].y), &b) && b.z() > 1e-6 && m1.project(R_c1_c0 * (b * (o.stereo_default_depth_m / b.z())) + t_c1_c0, &uv))
      right[i] = cv::Point2f(static_cast<float>(uv.x()), static_cast<float>(uv.y()));
  }
  std::vector<uchar> status, status_back;
  std::vector<float> err, err_back;
  const cv::TermCriteria scrit(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, o.stereo_klt_iterations, o.stereo_klt_epsilon);
  const cv::Size swin(o.stereo_klt_window, o.stereo_klt_window);
  cv::calcOpticalFlowPyrLK(f.stereo0(), f.pyr1, left, right, status, err, swin, o.pyramid_levels, scrit, cv::OPTFLOW_USE_INITIAL_FLOW);
  std::vector<cv::Point2f> back = left;
  cv::calcOpticalFlowPyrLK(f.pyr1, f.stereo0(), right, back, status_back, err_back, swin, o.pyramid_levels, scrit, cv::OPTFLOW_USE_INITIAL_FLOW);
  for (std::size_t i = 0; i < cur.size(); ++i) {
    if (!status[i] || !status_back[i] || !inside(right[i], m1, o.border_px)) continue;
    if (std::hypot(back[i].x - left[i].x, back[i].y - left[i].y) > o.stereo_max_lr_error_px) {
      st.why[i] = kLeftRight;
      continue;
    }
    const Vec2 a = undistort(m0, left[i]), b = undistort(m1, right[i]);
    if (!a.allFinite() || !b.allFinite()) continue;
    const Vec3 x0 = a.homogeneous(), x1 = b.homogeneous();
    const double e = epipolar_distance(E_c1_c0, x0, x1) * f1;
    st.epi[i] = e;
    if (e > o.stereo_max_epipolar_px) {
      st.why[i] = kEpipolar;
      continue;
    }
    // Depth along cam0's ray: minimize |x1 x (R d x0 + t)| over d.
    const Vec3 u = x1.cross(R_c1_c0 * x0), v = x1.cross(t_c1_c0);
    const double d = -u.dot(v) / std::max(u.squaredNorm(), 1e-18);
    if (!(d > o.stereo_min_depth_m && d < o.stereo_max_depth_m)) {
      st.why[i] = kDepth;
      continue;
    }
    st.matched[i] = 1;
    st.why[i] = kMatched;
  }
  return st;
}

/// Per cell, the wanted number of detection candidates: stereo-matched ones first, then by strength;
/// the kept ones get their ids. Then the stereo failure counts over the features kept.
void StereoFrontend::State::select_candidates(const std::vector<int>& cell_want, std::vector<Current>* cur_p, Stereo* st, FrameRecord* rec) {
  std::vector<Current>& cur = *cur_p;
  std::vector<std::size_t> order;
  for (std::size_t i = 0; i < cur.size(); ++i)
    if (cur[i].cell >= 0) order.push_back(i);
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    if (cur[a].cell != cur[b].cell) return cur[a].cell < cur[b].cell;
    if (st->matched[a] != st->matched[b]) return st->matched[a] > st->matched[b];
    return cur[a].rank < cur[b].rank;
  });
  std::vector<char> keep(cur.size(), 1);
  std::vector<int> taken(cell_want.size(), 0);
  for (std::size_t i : order) {
    const auto k = static_cast<std::size_t>(cur[i].cell);
    if (taken[k] < cell_want[k]) {
      ++taken[k];
      cur[i].track.id = next_id++;
      ++rec->detected;
    } else {
      keep[i] = 0;
    }
  }
  std::size_t w = 0;
  for (std::size_t i = 0; i < cur.size(); ++i) {
    if (!keep[i]) continue;
    cur[w] = std::move(cur[i]);
    st->matched[w] = st->matched[i];
    st->right[w] = st->right[i];
    st->epi[w] = st->epi[i];
    st->why[w] = st->why[i];
    ++w;
  }
  cur.resize(w);
  st->matched.resize(w);
  st->right.resize(w);
  st->epi.resize(w);
  st->why.resize(w);
  static constexpr StereoCheck kCheck[] = {StereoCheck::kKltLost, StereoCheck::kKltLost, StereoCheck::kRightToLeft, StereoCheck::kEpipolar,
                                           StereoCheck::kDepth};
  for (std::size_t i = 0; i < w; ++i) {
    const char f = st->why[i];
    rec->stereo_lost += f == kLost;
    rec->stereo_lr += f == kLeftRight;
    rec->stereo_epipolar += f == kEpipolar;
    rec->stereo_depth += f == kDepth;
    if (f == kMatched) continue;
    StereoFailure sf;
    sf.id = cur[i].track.id;
    sf.is_new = cur[i].is_new;
    sf.check = kCheck[static_cast<int>(f)];
    sf.px0 = Vec2(cur[i].track.px0.x, cur[i].track.px0.y);
    sf.px1 = Vec2(st->right[i].x, st->right[i].y);
    sf.epipolar_px = st->epi[i];
    rec->stereo_failures.push_back(sf);
  }
}

/// The frame's records with their quality signals; the tracks carried to the next frame, their
/// reference patches (re)anchored where missing or old.
void StereoFrontend::State::emit(const Frame& f, const FrontendOptions& o, const std::vector<Current>& cur, const Stereo& st, FrameRecord* rec) {
  const CameraModel& m0 = *cam0.model;
  const CameraModel& m1 = *cam1.model;
  const detail::ImageView view = f.view0();
  rec->features.reserve(cur.size());
  std::vector<Track> next;
  next.reserve(cur.size());
  last_prev_px.clear();
  for (std::size_t i = 0; i < cur.size(); ++i) {
    Track tr = cur[i].track;
    if (o.reference_refinement && (!tr.patch || ++tr.ref_age >= o.reference_max_age)) {
      auto patch = std::make_shared<detail::PatchTemplate>();
      if (patch->build(view, tr.px0.x, tr.px0.y, o.refinement_radius_px)) tr.patch = std::move(patch);
      else tr.patch.reset();
      tr.A.setIdentity();
      tr.alpha = tr.beta = 0.0;
      tr.ref_age = 0;
    }
    tr.stereo = st.matched[i];
    if (st.matched[i]) tr.px1 = st.right[i];
    FeatureObservation ob;
    ob.id = tr.id;
    ob.px0 = Vec2(tr.px0.x, tr.px0.y);
    ob.xy0 = undistort(m0, tr.px0);
    ob.stereo = tr.stereo;
    if (ob.stereo) {
      ob.px1 = Vec2(tr.px1.x, tr.px1.y);
      ob.xy1 = undistort(m1, tr.px1);
      ++rec->stereo_matches;
    }
    ob.age = tr.age;
    double grad = 0.0;
    min_eigen(f.im0, static_cast<int>(std::lround(tr.px0.x)), static_cast<int>(std::lround(tr.px0.y)), 3, &grad);
    ob.quality[QualitySignal::kDetectorScore] = tr.detector_score;
    ob.quality[QualitySignal::kKltResidual] = cur[i].klt_residual;
    ob.quality[QualitySignal::kForwardBackwardError] = cur[i].fb_error;
    ob.quality[QualitySignal::kPyramidLevel] = tr.level;
    ob.quality[QualitySignal::kStereoEpipolarError] = st.matched[i] ? st.epi[i] : std::nan("");
    ob.quality[QualitySignal::kGradientStrength] = grad;
    ob.quality[QualitySignal::kTrackAge] = tr.age;
    rec->features.push_back(ob);
    next.push_back(tr);
    last_prev_px.push_back(cur[i].prev_px);
  }
  tracks.swap(next);
}

void StereoFrontend::write_debug_image(const std::filesystem::path& png) const {
  const State& s = *state_;
  if (s.last0.empty()) throw IoError(png, "no frame processed yet");
  cv::Mat left, right, canvas;
  cv::cvtColor(s.last0, left, cv::COLOR_GRAY2BGR);
  cv::cvtColor(s.last1, right, cv::COLOR_GRAY2BGR);
  cv::hconcat(left, right, canvas);
  const float off = static_cast<float>(s.last0.cols);
  for (std::size_t i = 0; i < s.last.features.size(); ++i) {
    const FeatureObservation& o = s.last.features[i];
    const cv::Point2f p(static_cast<float>(o.px0.x()), static_cast<float>(o.px0.y()));
    // Colour by age: young green, old red; new detections blue.
    const double a = std::min(1.0, o.age / 30.0);
    const cv::Scalar colour = o.age == 0 ? cv::Scalar(255, 128, 0) : cv::Scalar(0, 255 * (1 - a), 255 * a);
    if (o.age > 0 && !std::isnan(s.last_prev_px[i].x)) cv::line(canvas, s.last_prev_px[i], p, colour, 1, cv::LINE_AA);
    cv::circle(canvas, p, 3, colour, 1, cv::LINE_AA);
    if (o.stereo) {
      const cv::Point2f q(static_cast<float>(o.px1.x()) + off, static_cast<float>(o.px1.y()));
      cv::circle(canvas, q, 3, colour, 1, cv::LINE_AA);
      cv::line(canvas, p, q, cv::Scalar(90, 90, 90), 1, cv::LINE_AA);
    }
  }
  // Stereo matches refused by the epipolar or depth check: red, to where cam1's KLT ended.
  for (const StereoFailure& sf : s.last.stereo_failures) {
    if (sf.check != StereoCheck::kEpipolar && sf.check != StereoCheck::kDepth) continue;
    const cv::Point2f p(static_cast<float>(sf.px0.x()), static_cast<float>(sf.px0.y()));
    const cv::Point2f q(static_cast<float>(sf.px1.x()) + off, static_cast<float>(sf.px1.y()));
    cv::drawMarker(canvas, p, cv::Scalar(0, 0, 255), cv::MARKER_TILTED_CROSS, 7, 1, cv::LINE_AA);
    cv::drawMarker(canvas, q, cv::Scalar(0, 0, 255), cv::MARKER_TILTED_CROSS, 7, 1, cv::LINE_AA);
    cv::line(canvas, p, q, cv::Scalar(0, 0, 200), 1, cv::LINE_AA);
  }
  const std::string text = std::to_string(s.last.features.size()) + " features, " + std::to_string(s.last.stereo_matches) +
                           " stereo, " + std::to_string(s.last.detected) + " new";
  cv::putText(canvas, text, cv::Point(8, 20), cv::FONT_HERSHEY_SIMPLEX, 0.6, cv::Scalar(0, 255, 255), 1, cv::LINE_AA);
  detail::write_image(png, canvas);
}

}  // namespace sulvio

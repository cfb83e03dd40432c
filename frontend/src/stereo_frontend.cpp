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
/// per pixel: returns the smaller eigenvalue, *grad the mean gradient magnitude. The window is
/// clamped to the image.
double min_eigen(const cv::Mat& im, int x, int y, int r, double* grad = nullptr) {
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
    return 0.0;
  }
  a /= n, b /= n, c /= n;
  if (grad) *grad = g / n;
  return 0.5 * (a + c) - std::sqrt(0.25 * (a - c) * (a - c) + b * b);
}

/// Distance (normalized image units) of x2 to the epipolar line l = E x1, both homogeneous.
double epipolar_distance(const Mat3& E, const Vec3& x1, const Vec3& x2) {
  const Vec3 l = E * x1;
  const double n = std::hypot(l.x(), l.y());
  return n > 0.0 ? std::abs(x2.dot(l)) / n : std::numeric_limits<double>::infinity();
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
    std::uint64_t id;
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

  // For the debug image.
  cv::Mat last0, last1;
  std::vector<cv::Point2f> last_prev_px;  ///< per current feature: previous position (NaN if new)
  FrameRecord last;

  Vec2 undistort(const CameraModel& m, const cv::Point2f& p) const {
    Vec2 xy;
    if (!m.undistort_normalized(Vec2(p.x, p.y), &xy)) return Vec2(std::nan(""), std::nan(""));
    return xy;
  }
};

StereoFrontend::StereoFrontend(const CameraCalibration& cam0, const CameraCalibration& cam1, const FrontendOptions& options)
    : opt_(options), s_(std::make_unique<State>()) {
  std::string why;
  if (!opt_.is_valid(&why)) throw std::invalid_argument("invalid frontend options: " + why);
  SULVIO_ASSERT(cam0.model && cam1.model, "calibration without a camera model");
  s_->cam0 = cam0;
  s_->cam1 = cam1;
  const SE3 T_c1_c0 = cam1.T_b_c.inverse() * cam0.T_b_c;
  s_->R_c1_c0 = T_c1_c0.so3().matrix();
  s_->t_c1_c0 = T_c1_c0.translation();
  s_->E_c1_c0 = hat(s_->t_c1_c0) * s_->R_c1_c0;
  // Pixels per normalized unit: the Jacobian of the projection at the principal ray.
  Eigen::Matrix<double, 2, 3> J;
  Vec2 uv;
  cam0.model->project(Vec3(0, 0, 1), &uv, &J);
  s_->f0 = std::sqrt(std::abs(J(0, 0) * J(1, 1)));
  cam1.model->project(Vec3(0, 0, 1), &uv, &J);
  s_->f1 = std::sqrt(std::abs(J(0, 0) * J(1, 1)));
  if (opt_.equalization == FrontendOptions::Equalization::kClahe) s_->clahe = cv::createCLAHE(opt_.clahe_clip, cv::Size(8, 8));
}

StereoFrontend::~StereoFrontend() = default;
StereoFrontend::StereoFrontend(StereoFrontend&&) noexcept = default;
StereoFrontend& StereoFrontend::operator=(StereoFrontend&&) noexcept = default;

void StereoFrontend::reset() {
  s_->has_prev = false;
  s_->tracks.clear();
  s_->prev_pyr.clear();
}

FrameRecord StereoFrontend::process(int64_t t_ns, const GrayImage& image0, const GrayImage& image1, const std::optional<Mat3>& R_prev_cur) {
  State& s = *s_;
  const auto t_start = Clock::now();
  FrameRecord rec;
  rec.t_ns = t_ns;
  SULVIO_ASSERT(image0.width == s.cam0.model->width() && image0.height == s.cam0.model->height() && image1.width == s.cam1.model->width() &&
                    image1.height == s.cam1.model->height(),
                "image size differs from the calibration");

  // Preprocessing and pyramids.
  auto t0 = Clock::now();
  cv::Mat im0 = wrap(image0), im1 = wrap(image1);
  if (opt_.equalization == FrontendOptions::Equalization::kHistogram) {
    cv::Mat a, b;
    cv::equalizeHist(im0, a);
    cv::equalizeHist(im1, b);
    im0 = a, im1 = b;
  } else if (opt_.equalization == FrontendOptions::Equalization::kClahe) {
    cv::Mat a, b;
    s.clahe->apply(im0, a);
    s.clahe->apply(im1, b);
    im0 = a, im1 = b;
  }
  const cv::Size win(opt_.klt_window, opt_.klt_window);
  const cv::TermCriteria crit(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, opt_.klt_iterations, opt_.klt_epsilon);
  std::vector<cv::Mat> pyr0, pyr1;
  // The pyramids' borders must fit the larger of the two KLT windows.
  const int wmax = std::max(opt_.klt_window, opt_.stereo_klt_window);
  const cv::Size pyr_win(wmax, wmax);
  const int levels0 = cv::buildOpticalFlowPyramid(im0, pyr0, pyr_win, opt_.pyramid_levels, true);  // may be fewer for small images
  if (opt_.stereo_gain_compensation) {
    cv::Scalar m0, s0, m1, s1;
    cv::meanStdDev(im0, m0, s0);
    cv::meanStdDev(im1, m1, s1);
    if (s1[0] > 1e-3) {
      const double gain = s0[0] / s1[0];
      cv::Mat adjusted;
      im1.convertTo(adjusted, CV_8U, gain, m0[0] - gain * m1[0]);
      im1 = adjusted;
    }
  }
  cv::buildOpticalFlowPyramid(im1, pyr1, pyr_win, opt_.pyramid_levels, true);
  rec.timings.pyramid_ms = ms_since(t0);

  const CameraModel& m0 = *s.cam0.model;
  const CameraModel& m1 = *s.cam1.model;
  const double border = opt_.border_px;
  auto inside = [&](const cv::Point2f& p, const CameraModel& m) {
    return p.x >= border && p.y >= border && p.x <= m.width() - 1 - border && p.y <= m.height() - 1 - border;
  };

  struct Current {
    State::Track track;
    cv::Point2f prev_px;
    bool is_new;
    double klt_residual = 0.0, fb_error = 0.0;
    bool drop = false;
    int cell = -1;  ///< for a detection candidate: its grid cell (-1: a tracked feature)
    int rank = 0;   ///< candidate order within the cell (by corner strength)
  };
  std::vector<int> cell_want;  // per cell: how many candidates to keep
  std::vector<Current> cur;

  // Temporal tracking with the forward-backward check.
  t0 = Clock::now();
  if (s.has_prev && !s.tracks.empty()) {
    std::vector<cv::Point2f> prev, next, back;
    for (const auto& tr : s.tracks) prev.push_back(tr.px0);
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
    cv::calcOpticalFlowPyrLK(s.prev_pyr, pyr0, prev, next, st, err, win, opt_.pyramid_levels, crit, flags);
    back = prev;
    cv::calcOpticalFlowPyrLK(pyr0, s.prev_pyr, next, back, st_back, err_back, win, opt_.pyramid_levels, crit, cv::OPTFLOW_USE_INITIAL_FLOW);
    for (std::size_t i = 0; i < prev.size(); ++i) {
      const double fb = std::hypot(back[i].x - prev[i].x, back[i].y - prev[i].y);
      if (!st[i] || !st_back[i] || fb > opt_.max_fb_error_px || !inside(next[i], m0)) {
        ++rec.rejected_fb;
        continue;
      }
      Current c;
      c.track = s.tracks[i];
      c.track.px0 = next[i];
      c.track.age += 1;
      c.prev_px = prev[i];
      c.is_new = false;
      c.klt_residual = err[i];
      c.fb_error = fb;
      cur.push_back(c);
    }
  }
  // Against drift: align each tracked feature with its reference patch (affine warp, gain, bias),
  // started from the frame-to-frame result; a failed or implausible alignment re-anchors the track.
  const detail::ImageView view{im0.ptr<std::uint8_t>(0), im0.cols, im0.rows, im0.step[0]};
  if (opt_.reference_refinement)
    for (Current& c : cur) {
      State::Track& tr = c.track;
      if (!tr.patch) continue;
      const auto r = tr.patch->align(view, tr.A, Eigen::Vector2d(tr.px0.x, tr.px0.y), tr.alpha, tr.beta, 6, 0.01);
      const Eigen::Vector2d shift = r.t - Eigen::Vector2d(tr.px0.x, tr.px0.y);
      const Eigen::JacobiSVD<Eigen::Matrix2d> svd(r.A);
      const bool plausible = r.ok && shift.norm() < opt_.refinement_max_shift_px && r.rms < opt_.refinement_max_rms_dn &&
                             svd.singularValues()(1) > 0.67 && svd.singularValues()(0) < 1.5 && inside(cv::Point2f(static_cast<float>(r.t.x()), static_cast<float>(r.t.y())), m0);
      if (plausible) {
        tr.px0 = cv::Point2f(static_cast<float>(r.t.x()), static_cast<float>(r.t.y()));
        tr.A = r.A;
        tr.alpha = r.alpha;
        tr.beta = r.beta;
      } else if (opt_.drop_on_refinement_failure) {
        c.drop = true;  // the patch changed beyond an affine warp: typically a corner made by an occlusion
      } else {
        tr.patch.reset();  // re-anchored below, at the frame-to-frame position
      }
    }
  {
    std::vector<Current> kept;
    for (Current& c : cur)
      if (!c.drop) kept.push_back(std::move(c));
    rec.rejected_refinement = cur.size() - kept.size();
    cur.swap(kept);
  }
  rec.timings.temporal_ms = ms_since(t0);

  // RANSAC on the tracked features.
  t0 = Clock::now();
  // Auto, or 2-point without a rotation for this frame: 5-point.
  RansacModel model = opt_.ransac;
  if (model == RansacModel::kAuto || model == RansacModel::kTwoPointGyro)
    model = R_prev_cur ? RansacModel::kTwoPointGyro : RansacModel::kEssential5pt;
  if (model != RansacModel::kNone && cur.size() >= 8) {
    std::vector<Vec3> x1(cur.size()), x2(cur.size());
    std::vector<char> ok(cur.size(), 1);
    for (std::size_t i = 0; i < cur.size(); ++i) {
      const Vec2 a = s.undistort(m0, cur[i].prev_px), b = s.undistort(m0, cur[i].track.px0);
      x1[i] = a.homogeneous(), x2[i] = b.homogeneous();
      ok[i] = a.allFinite() && b.allFinite();
    }
    const double thr = opt_.ransac_threshold_px / s.f0;
    std::vector<char> inlier(cur.size(), 1);
    if (model == RansacModel::kTwoPointGyro && R_prev_cur) {
      const Mat3 R_cur_prev = R_prev_cur->transpose();
      std::vector<Vec3> n(cur.size());
      for (std::size_t i = 0; i < cur.size(); ++i) n[i] = (R_cur_prev * x1[i]).cross(x2[i]);
      auto count = [&](const Vec3& t, std::vector<char>* mask) {
        const Mat3 E = hat(t) * R_cur_prev;
        std::size_t c = 0;
        for (std::size_t i = 0; i < cur.size(); ++i) {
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
        for (std::size_t i = 0; i < cur.size(); ++i) {
          const Vec3 r = R_cur_prev * x1[i];
          const bool in = ok[i] && (r.hnormalized() - x2[i].hnormalized()).norm() < thr;
          if (mask) (*mask)[i] = in;
          c += in;
        }
        return c;
      };
      std::size_t best = count_rotation(&inlier);
      std::mt19937_64 rng(opt_.ransac_seed);
      std::uniform_int_distribution<std::size_t> pick(0, cur.size() - 1);
      int iterations = opt_.ransac_max_iterations;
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
          const double w = static_cast<double>(c) / static_cast<double>(cur.size());
          const double need = std::log(1.0 - opt_.ransac_confidence) / std::log(std::max(1e-12, 1.0 - w * w));
          iterations = std::min(opt_.ransac_max_iterations, static_cast<int>(std::ceil(need)));
        }
      }
    } else if (model == RansacModel::kEssential5pt) {
      std::vector<cv::Point2d> p1, p2;
      std::vector<std::size_t> idx;
      for (std::size_t i = 0; i < cur.size(); ++i)
        if (ok[i]) {
          p1.emplace_back(x1[i].x(), x1[i].y());
          p2.emplace_back(x2[i].x(), x2[i].y());
          idx.push_back(i);
        }
      if (p1.size() >= 5) {
        std::fill(inlier.begin(), inlier.end(), 0);
        cv::Mat mask;
        const cv::Mat E = cv::findEssentialMat(p1, p2, cv::Mat::eye(3, 3, CV_64F), cv::RANSAC, opt_.ransac_confidence, thr, mask);
        if (!E.empty() && mask.total() == p1.size()) {
          for (std::size_t k = 0; k < idx.size(); ++k) inlier[idx[k]] = mask.at<uchar>(static_cast<int>(k)) != 0;
        } else {
          for (std::size_t k = 0; k < idx.size(); ++k) inlier[idx[k]] = 1;  // degenerate: keep rather than drop all
        }
      }
    }
    std::vector<Current> kept;
    for (std::size_t i = 0; i < cur.size(); ++i)
      if (inlier[i]) kept.push_back(cur[i]);
    rec.rejected_ransac = cur.size() - kept.size();
    cur.swap(kept);
  }
  rec.tracked = cur.size();
  rec.timings.ransac_ms = ms_since(t0);

  // Detection in the grid cells that lack features.
  t0 = Clock::now();
  const int W = m0.width(), H = m0.height();
  const int cells = opt_.grid_cols * opt_.grid_rows;
  const int cap = (opt_.target_features + cells - 1) / cells;
  if (static_cast<int>(cur.size()) < opt_.target_features) {
    std::vector<int> count(static_cast<std::size_t>(cells), 0);
    cv::Mat mask(H, W, CV_8UC1, cv::Scalar(255));
    auto cell_of = [&](const cv::Point2f& p) {
      const int cx = std::clamp(static_cast<int>(p.x * opt_.grid_cols / W), 0, opt_.grid_cols - 1);
      const int cy = std::clamp(static_cast<int>(p.y * opt_.grid_rows / H), 0, opt_.grid_rows - 1);
      return cy * opt_.grid_cols + cx;
    };
    for (const Current& c : cur) {
      ++count[static_cast<std::size_t>(cell_of(c.track.px0))];
      cv::circle(mask, c.track.px0, static_cast<int>(opt_.min_distance_px), cv::Scalar(0), -1);
    }
    int total = static_cast<int>(cur.size());
    // Cells in order of need, so that the emptiest are filled first.
    std::vector<int> order(static_cast<std::size_t>(cells));
    for (int k = 0; k < cells; ++k) order[static_cast<std::size_t>(k)] = k;
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return count[static_cast<std::size_t>(a)] < count[static_cast<std::size_t>(b)]; });
    cell_want.assign(static_cast<std::size_t>(cells), 0);
    for (int k : order) {
      const int want = std::min(cap - count[static_cast<std::size_t>(k)], opt_.target_features - total);
      if (want <= 0) continue;
      cell_want[static_cast<std::size_t>(k)] = want;
      const int cx = k % opt_.grid_cols, cy = k / opt_.grid_cols;
      const int x0 = std::max(opt_.border_px, cx * W / opt_.grid_cols), x1 = std::min(W - opt_.border_px, (cx + 1) * W / opt_.grid_cols);
      const int y0 = std::max(opt_.border_px, cy * H / opt_.grid_rows), y1 = std::min(H - opt_.border_px, (cy + 1) * H / opt_.grid_rows);
      if (x1 - x0 < 8 || y1 - y0 < 8) continue;
      const cv::Rect roi(x0, y0, x1 - x0, y1 - y0);
      std::vector<cv::Point2f> corners;
      // More candidates than needed: the stereo stage below keeps those it can match first.
      cv::goodFeaturesToTrack(im0(roi), corners, want * opt_.detection_candidates, opt_.quality_level, opt_.min_distance_px, mask(roi), 3,
                              false);
      int rank = 0, kept_in_cell = 0;
      for (cv::Point2f p : corners) {
        p.x += static_cast<float>(x0);
        p.y += static_cast<float>(y0);
        const double score = min_eigen(im0, static_cast<int>(p.x), static_cast<int>(p.y), 3);
        if (score < opt_.min_detector_score) continue;
        Current c;
        c.cell = k;
        c.rank = rank++;
        c.track.px0 = p;
        c.track.age = 0;
        c.track.detector_score = score;
        // Characteristic scale: the level whose 7x7 window sees the strongest corner.
        double best = -1.0;
        for (int l = 0; l <= levels0; ++l) {
          const cv::Mat& level = pyr0[static_cast<std::size_t>(2 * l)];
          const double sc = static_cast<double>(1 << l);
          const double e = min_eigen(level, static_cast<int>(p.x / sc), static_cast<int>(p.y / sc), 3);
          if (e > best) best = e, c.track.level = l;
        }
        c.prev_px = cv::Point2f(std::nanf(""), std::nanf(""));
        c.is_new = true;
        cur.push_back(c);
        cv::circle(mask, p, static_cast<int>(opt_.min_distance_px), cv::Scalar(0), -1);
        if (kept_in_cell++ < want) ++total;
      }
    }
  }
  rec.timings.detect_ms = ms_since(t0);

  // Stereo: KLT into cam1 from a geometric seed, right-to-left check, epipolar and depth checks.
  t0 = Clock::now();
  std::vector<char> matched(cur.size(), 0);
  std::vector<cv::Point2f> right(cur.size());
  std::vector<double> epi(cur.size(), std::nan(""));
  enum Failure : char { kMatched, kLost, kLeftRight, kEpipolar, kDepth };
  std::vector<char> why(cur.size(), kLost);
  if (!cur.empty()) {
    std::vector<cv::Point2f> left(cur.size());
    for (std::size_t i = 0; i < cur.size(); ++i) {
      left[i] = cur[i].track.px0;
      const State::Track& tr = cur[i].track;
      if (!cur[i].is_new && tr.stereo) {
        right[i] = tr.px1 + (tr.px0 - cur[i].prev_px);  // last disparity, moved with the left point
      } else {
        Vec3 b;
        Vec2 uv;
        right[i] = left[i];
        if (m0.unproject(Vec2(left[i].x, left[i].y), &b) && b.z() > 1e-6 &&
            m1.project(s.R_c1_c0 * (b * (opt_.stereo_default_depth_m / b.z())) + s.t_c1_c0, &uv))
          right[i] = cv::Point2f(static_cast<float>(uv.x()), static_cast<float>(uv.y()));
      }
    }
    std::vector<uchar> st, st_back;
    std::vector<float> err, err_back;
    const cv::TermCriteria scrit(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, opt_.stereo_klt_iterations, opt_.stereo_klt_epsilon);
    const cv::Size swin(opt_.stereo_klt_window, opt_.stereo_klt_window);
    cv::calcOpticalFlowPyrLK(pyr0, pyr1, left, right, st, err, swin, opt_.pyramid_levels, scrit, cv::OPTFLOW_USE_INITIAL_FLOW);
    std::vector<cv::Point2f> back = left;
    cv::calcOpticalFlowPyrLK(pyr1, pyr0, right, back, st_back, err_back, swin, opt_.pyramid_levels, scrit, cv::OPTFLOW_USE_INITIAL_FLOW);
    for (std::size_t i = 0; i < cur.size(); ++i) {
      if (!st[i] || !st_back[i] || !inside(right[i], m1)) {
        continue;
      }
      if (std::hypot(back[i].x - left[i].x, back[i].y - left[i].y) > opt_.stereo_max_lr_error_px) {
        why[i] = kLeftRight;
        continue;
      }
      const Vec2 a = s.undistort(m0, left[i]), b = s.undistort(m1, right[i]);
      if (!a.allFinite() || !b.allFinite()) continue;
      const Vec3 x0 = a.homogeneous(), x1 = b.homogeneous();
      const double e = epipolar_distance(s.E_c1_c0, x0, x1) * s.f1;
      if (e > opt_.stereo_max_epipolar_px) {
        why[i] = kEpipolar;
        continue;
      }
      // Depth along cam0's ray: minimize |x1 x (R d x0 + t)| over d.
      const Vec3 u = x1.cross(s.R_c1_c0 * x0), v = x1.cross(s.t_c1_c0);
      const double d = -u.dot(v) / std::max(u.squaredNorm(), 1e-18);
      if (!(d > opt_.stereo_min_depth_m && d < opt_.stereo_max_depth_m)) {
        why[i] = kDepth;
        continue;
      }
      matched[i] = 1;
      why[i] = kMatched;
      epi[i] = e;
    }
  }
  // Keep, per cell, the wanted number of candidates: stereo-matched ones first, then by strength.
  {
    std::vector<std::size_t> order;
    for (std::size_t i = 0; i < cur.size(); ++i)
      if (cur[i].cell >= 0) order.push_back(i);
    std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
      if (cur[a].cell != cur[b].cell) return cur[a].cell < cur[b].cell;
      if (matched[a] != matched[b]) return matched[a] > matched[b];
      return cur[a].rank < cur[b].rank;
    });
    std::vector<char> keep(cur.size(), 1);
    std::vector<int> taken(cell_want.size(), 0);
    for (std::size_t i : order) {
      const auto k = static_cast<std::size_t>(cur[i].cell);
      if (taken[k] < cell_want[k]) {
        ++taken[k];
        cur[i].track.id = s.next_id++;
        ++rec.detected;
      } else {
        keep[i] = 0;
      }
    }
    std::size_t w = 0;
    for (std::size_t i = 0; i < cur.size(); ++i) {
      if (!keep[i]) continue;
      cur[w] = std::move(cur[i]);
      matched[w] = matched[i];
      right[w] = right[i];
      epi[w] = epi[i];
      why[w] = why[i];
      ++w;
    }
    cur.resize(w);
    matched.resize(w);
    right.resize(w);
    epi.resize(w);
    why.resize(w);
  }
  // Failure counts over the features kept (not over discarded candidates).
  for (char f : why) {
    rec.stereo_lost += f == kLost;
    rec.stereo_lr += f == kLeftRight;
    rec.stereo_epipolar += f == kEpipolar;
    rec.stereo_depth += f == kDepth;
  }
  rec.timings.stereo_ms = ms_since(t0);

  // Records and quality signals.
  t0 = Clock::now();
  rec.features.reserve(cur.size());
  std::vector<State::Track> tracks;
  tracks.reserve(cur.size());
  s.last_prev_px.clear();
  for (std::size_t i = 0; i < cur.size(); ++i) {
    State::Track tr = cur[i].track;
    if (opt_.reference_refinement && (!tr.patch || ++tr.ref_age >= opt_.reference_max_age)) {
      auto patch = std::make_shared<detail::PatchTemplate>();
      if (patch->build(view, tr.px0.x, tr.px0.y, opt_.refinement_radius_px)) tr.patch = std::move(patch);
      else tr.patch.reset();
      tr.A.setIdentity();
      tr.alpha = tr.beta = 0.0;
      tr.ref_age = 0;
    }
    tr.stereo = matched[i];
    if (matched[i]) tr.px1 = right[i];
    FeatureObservation o;
    o.id = tr.id;
    o.px0 = Vec2(tr.px0.x, tr.px0.y);
    o.xy0 = s.undistort(m0, tr.px0);
    o.stereo = tr.stereo;
    if (o.stereo) {
      o.px1 = Vec2(tr.px1.x, tr.px1.y);
      o.xy1 = s.undistort(m1, tr.px1);
      ++rec.stereo_matches;
    }
    o.age = tr.age;
    double grad = 0.0;
    min_eigen(im0, static_cast<int>(std::lround(tr.px0.x)), static_cast<int>(std::lround(tr.px0.y)), 3, &grad);
    o.quality[QualitySignal::kDetectorScore] = tr.detector_score;
    o.quality[QualitySignal::kKltResidual] = cur[i].klt_residual;
    o.quality[QualitySignal::kForwardBackwardError] = cur[i].fb_error;
    o.quality[QualitySignal::kPyramidLevel] = tr.level;
    o.quality[QualitySignal::kStereoEpipolarError] = epi[i];
    o.quality[QualitySignal::kGradientStrength] = grad;
    o.quality[QualitySignal::kTrackAge] = tr.age;
    rec.features.push_back(o);
    tracks.push_back(tr);
    s.last_prev_px.push_back(cur[i].prev_px);
  }
  s.tracks.swap(tracks);
  s.prev_pyr = std::move(pyr0);
  s.has_prev = true;
  rec.timings.signals_ms = ms_since(t0);
  rec.timings.total_ms = ms_since(t_start);
  s.last0 = im0.clone();
  s.last1 = im1.clone();
  s.last = rec;
  return rec;
}

void StereoFrontend::write_debug_image(const std::filesystem::path& png) const {
  const State& s = *s_;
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
  const std::string text = std::to_string(s.last.features.size()) + " features, " + std::to_string(s.last.stereo_matches) +
                           " stereo, " + std::to_string(s.last.detected) + " new";
  cv::putText(canvas, text, cv::Point(8, 20), cv::FONT_HERSHEY_SIMPLEX, 0.6, cv::Scalar(0, 255, 255), 1, cv::LINE_AA);
  detail::write_image(png, canvas);
}

}  // namespace sulvio

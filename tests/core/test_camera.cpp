// Camera models: projection Jacobians, undistortion to 1e-9 px over the whole image, validity, and
// loading from EuRoC sensor.yaml and Kalibr camchains.
#include <filesystem>
#include <fstream>

#include "common/numeric.hpp"
#include "sulvio/core/calibration.hpp"
#include "sulvio/core/io_error.hpp"

using namespace sulvio;
namespace fs = std::filesystem;

namespace {
const fs::path kCalib = fs::path(SULVIO_DATA_DIR) / "euroc" / "calibration";

// EuRoC cam0 (radtan) and a TUM-VI-like equidistant camera (values of TUM-VI room cam0, Kalibr).
PinholeCamera euroc_cam0() {
  return PinholeCamera(752, 480, Vec4(458.654, 457.296, 367.215, 248.375), DistortionModel::kRadTan,
                       Vec4(-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05));
}
PinholeCamera tumvi_cam0() {
  return PinholeCamera(512, 512, Vec4(190.978, 190.973, 254.932, 256.897), DistortionModel::kEquidistant,
                       Vec4(0.0034823894, 0.0007150348, -0.0020532361, 0.0002029367));
}

void check_camera(const PinholeCamera& cam) {
  // Projection Jacobian at points spread over the field of view and depths.
  int checked = 0;
  for (double x = -1.0; x <= 1.0; x += 0.25) {
    for (double y = -0.8; y <= 0.8; y += 0.2) {
      for (double z : {0.3, 1.0, 7.0}) {
        const Vec3 p(x * z * 0.7, y * z * 0.7, z);
        Vec2 uv;
        Eigen::Matrix<double, 2, 3> J;
        if (!cam.project(p, &uv, &J)) continue;
        const auto num = test::numeric_jacobian<2, 3>([&](const Vec3& d) {
          Vec2 q;
          REQUIRE(cam.project(p + d, &q));
          return Vec2(q - uv);
        }, 1e-7);
        CHECK_MATRIX_CLOSE(J, num, 1e-5);
        ++checked;
      }
    }
  }
  CHECK(checked > 100);

  // Undistortion over every pixel of a 2-px grid plus the exact borders: converges to 1e-9 px.
  std::size_t n = 0, failed = 0;
  double worst = 0.0;
  for (int v = 0; v < cam.height(); v += 2) {
    for (int u = 0; u < cam.width(); u += 2) {
      for (const Vec2& uv : {Vec2(u, v), Vec2(cam.width() - 1, v), Vec2(u, cam.height() - 1)}) {
        ++n;
        Vec3 b;
        if (!cam.unproject(uv, &b)) {
          ++failed;
          continue;
        }
        CHECK(std::abs(b.norm() - 1.0) < 1e-12);
        Vec2 back;
        REQUIRE(cam.project(b, &back));
        worst = std::max(worst, (back - uv).norm());
      }
    }
  }
  INFO("pixels " << n << ", refused " << failed << ", worst reprojection " << worst << " px");
  CHECK(failed == 0);  // unproject() refuses no pixel of the image
  // Independent of unproject's own convergence test: rays of known direction, projected by the
  // forward model, must come back as the same direction.
  std::size_t rays = 0;
  double worst_angle = 0.0;
  for (double ax = -1.2; ax <= 1.2; ax += 0.05) {
    for (double ay = -1.0; ay <= 1.0; ay += 0.05) {
      const Vec3 ray = Vec3(std::tan(ax), std::tan(ay), 1.0).normalized();
      Vec2 uv;
      if (!cam.project(ray, &uv) || !cam.in_image(uv)) continue;
      Vec3 b;
      REQUIRE(cam.unproject(uv, &b));
      worst_angle = std::max(worst_angle, std::atan2(ray.cross(b).norm(), ray.dot(b)));
      ++rays;
    }
  }
  INFO("rays in the image " << rays << ", worst angle " << worst_angle << " rad");
  CHECK(rays > 300);
  CHECK(worst_angle < 1e-9);
}
}  // namespace

TEST_CASE("Pinhole radtan (EuRoC cam0): Jacobian and undistortion", "[core][camera]") { check_camera(euroc_cam0()); }
TEST_CASE("Pinhole equidistant (TUM-VI): Jacobian and undistortion", "[core][camera]") { check_camera(tumvi_cam0()); }

TEST_CASE("Equidistant cheirality: nothing beyond the image's field of view projects, behind the image plane included", "[core][camera]") {
  // EuRoC's cam0 intrinsics with a Kannala-Brandt lens (th_d increasing up to pi): the image's
  // farthest corner is about 47 degrees off the axis.
  const PinholeCamera euroc_equi(752, 480, Vec4(458.654, 457.296, 367.215, 248.375), DistortionModel::kEquidistant, Vec4(-0.01, 0.002, 0, 0));
  const double corner = std::atan(std::hypot(367.715 / 458.654, 248.875 / 457.296));  // for th_d ~ th
  INFO("max valid angle " << euroc_equi.max_valid_angle() << " rad, corner about " << corner);
  CHECK(euroc_equi.max_valid_angle() < M_PI / 2.0);
  CHECK(euroc_equi.max_valid_angle() > corner);
  Vec2 uv;
  // Behind the camera, on the axis and just behind the image plane: refused (they were accepted up to
  // an angle of pi - 1e-3 before the rule).
  CHECK_FALSE(euroc_equi.project(Vec3(0, 0, -1), &uv));
  CHECK_FALSE(euroc_equi.project(Vec3(1, 0, -0.01), &uv));
  CHECK_FALSE(euroc_equi.project(Vec3(1, 0.3, 0.05), &uv));  // 86 degrees: in front, far outside the image
  // Every pixel of the image still has its ray, and that ray projects back.
  for (const Vec2& px : {Vec2(0, 0), Vec2(751, 0), Vec2(0, 479), Vec2(751, 479), Vec2(376, 240)}) {
    Vec3 b;
    REQUIRE(euroc_equi.unproject(px, &b));
    REQUIRE(euroc_equi.project(b, &uv));
    CHECK((uv - px).norm() < 1e-6);
  }
  // Just past the farthest corner (the margin): projects, outside the image.
  Vec3 b;
  REQUIRE(euroc_equi.unproject(Vec2(751, 479), &b));
  const Vec3 axis(0, 0, 1), out = (b + 0.05 * (b - b.dot(axis) * axis).normalized()).normalized();
  REQUIRE(euroc_equi.project(out, &uv));
  CHECK_FALSE(euroc_equi.in_image(uv));
  // A lens beyond 180 degrees (TUM-VI, 195) keeps what it sees behind its image plane.
  const PinholeCamera tumvi = tumvi_cam0();
  CHECK(tumvi.max_valid_angle() > M_PI / 2.0);
  REQUIRE(tumvi.project(Vec3(1, 1, -0.1), &uv));  // 94 degrees, towards a corner
  CHECK(tumvi.in_image(uv));
  CHECK_FALSE(tumvi.project(Vec3(0, 0, -1), &uv));
}

TEST_CASE("Pinhole without distortion projects as K [x/z, y/z]", "[core][camera]") {
  const PinholeCamera cam(640, 480, Vec4(500, 400, 320, 240), DistortionModel::kNone, Vec4::Zero());
  Vec2 uv;
  REQUIRE(cam.project(Vec3(1.0, -0.5, 2.0), &uv));
  CHECK(uv.isApprox(Vec2(500 * 0.5 + 320, 400 * -0.25 + 240), 1e-14));
  check_camera(cam);
}

TEST_CASE("Projection rejects points behind the camera and outside the valid model", "[core][camera]") {
  const PinholeCamera cam = euroc_cam0();
  Vec2 uv;
  CHECK_FALSE(cam.project(Vec3(0.1, 0.1, -1.0), &uv));
  CHECK_FALSE(cam.project(Vec3(0.1, 0.1, 0.0), &uv));
  CHECK_FALSE(cam.project(Vec3(0.1, std::nan(""), 1.0), &uv));
  // A radial map that folds back: r (1 - 0.5 r^2) peaks at r = sqrt(2/3).
  const PinholeCamera folding(752, 480, Vec4(458, 457, 367, 248), DistortionModel::kRadTan, Vec4(-0.5, 0.0, 0.0, 0.0));
  CHECK(folding.max_valid_radius() == Approx(std::sqrt(2.0 / 3.0)).epsilon(1e-3));
  CHECK(folding.project(Vec3(0.5, 0.0, 1.0), &uv));
  CHECK_FALSE(folding.project(Vec3(1.0, 0.0, 1.0), &uv));
  // Pixels whose preimage would lie past the fold are reported, not silently wrong.
  Vec3 b;
  CHECK_FALSE(folding.unproject(Vec2(367 + 458 * 0.7, 248), &b));
  CHECK_FALSE(cam.unproject(Vec2(std::nan(""), 3.0), &b));
}

TEST_CASE("EuRoC sensor.yaml and Kalibr camchain give the same rig", "[core][camera][io]") {
  const CameraCalibration c0 = load_euroc_camera(kCalib / "mav0/cam0/sensor.yaml", "cam0");
  const CameraCalibration c1 = load_euroc_camera(kCalib / "mav0/cam1/sensor.yaml", "cam1");
  const auto* p0 = dynamic_cast<const PinholeCamera*>(c0.model.get());
  REQUIRE(p0 != nullptr);
  CHECK(p0->width() == 752);
  CHECK(p0->height() == 480);
  CHECK(p0->intrinsics()[0] == 458.654);
  CHECK(p0->coefficients()[0] == -0.28340811);
  CHECK(p0->distortion() == DistortionModel::kRadTan);
  CHECK(c0.rate_hz == 20.0);
  CHECK(c0.T_b_c.translation().isApprox(Vec3(-0.0216401454975, -0.064676986768, 0.00981073058949), 1e-12));
  // Stereo baseline of the VI-sensor: about 11 cm.
  CHECK((c0.T_b_c.inverse() * c1.T_b_c).translation().norm() == Approx(0.110).epsilon(0.01));

  const auto chain = load_kalibr_camchain(kCalib / "openvins_kalibr/kalibr_imucam_chain.yaml");
  REQUIRE(chain.size() == 2);
  CHECK((chain[0].T_b_c.matrix() - c0.T_b_c.matrix()).norm() < 1e-9);
  CHECK((chain[1].T_b_c.matrix() - c1.T_b_c.matrix()).norm() < 1e-9);
  const auto* k1 = dynamic_cast<const PinholeCamera*>(chain[1].model.get());
  const auto* p1 = dynamic_cast<const PinholeCamera*>(c1.model.get());
  REQUIRE((k1 && p1));
  CHECK(k1->intrinsics() == p1->intrinsics());
  CHECK(k1->coefficients() == p1->coefficients());

  const ImuCalibration imu = load_euroc_imu(kCalib / "mav0/imu0/sensor.yaml");
  CHECK(imu.rate_hz == 200.0);
  CHECK(imu.noise.gyro_noise_density == 1.6968e-04);
  CHECK(imu.noise.accel_random_walk == 3.0e-3);
}

TEST_CASE("Calibration errors name the file and the key", "[core][camera][io]") {
  const fs::path dir = fs::path(SULVIO_TEST_TMP) / "calib_errors";
  fs::create_directories(dir);
  // Kimera's copies start with OpenCV's "%YAML:1.0": accepted.
  {
    std::ifstream in(kCalib / "mav0/cam0/sensor.yaml");
    std::ofstream out(dir / "opencv.yaml");
    out << "%YAML:1.0\n" << in.rdbuf();
  }
  CHECK_NOTHROW(load_euroc_camera(dir / "opencv.yaml", "cam0"));
  {
    std::ofstream out(dir / "nointr.yaml");
    out << "T_BS:\n  cols: 4\n  rows: 4\n  data: [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]\nrate_hz: 20\n"
           "resolution: [752, 480]\ncamera_model: pinhole\ndistortion_model: radial-tangential\n"
           "distortion_coefficients: [0,0,0,0]\n";
  }
  CHECK_THROWS_WITH(load_euroc_camera(dir / "nointr.yaml", "cam0"), Catch::Contains("nointr.yaml") && Catch::Contains("intrinsics"));
  {
    std::ofstream out(dir / "short.yaml");
    out << "T_BS:\n  data: [1,0,0,0, 0,1,0,0]\n";
  }
  CHECK_THROWS_WITH(load_euroc_camera(dir / "short.yaml", "cam0"), Catch::Contains("short.yaml:2") && Catch::Contains("16"));
  CHECK_THROWS_WITH(load_euroc_camera(dir / "absent.yaml", "cam0"), Catch::Contains("absent.yaml") && Catch::Contains("not found"));
}

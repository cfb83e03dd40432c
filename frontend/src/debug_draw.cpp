#include "sulvio/frontend/debug_draw.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "sulvio/core/io_error.hpp"
#include "write_image.hpp"

namespace sulvio {

void write_ellipse_image(const std::filesystem::path& png, const GrayImage& image, const std::vector<PixelEllipse>& ellipses,
                         const EllipseDrawing& d) {
  if (image.empty()) throw IoError(png, "no image to draw on");
  const cv::Mat grey(image.height, image.width, CV_8UC1, const_cast<std::uint8_t*>(image.pixels.data()));
  cv::Mat canvas;
  cv::cvtColor(grey, canvas, cv::COLOR_GRAY2BGR);
  const double lo = std::log(d.sigma_red), hi = std::log(d.sigma_blue);
  for (const PixelEllipse& e : ellipses) {
    if (!e.uv.allFinite() || !e.covariance.allFinite()) continue;
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(0.5 * (e.covariance + e.covariance.transpose()));
    const Eigen::Vector2d ev = es.eigenvalues().cwiseMax(0.0);
    const double sigma = std::pow(std::max(ev(0) * ev(1), 1e-30), 0.25);
    const double u = std::clamp((std::log(sigma) - lo) / (hi - lo), 0.0, 1.0);  // 0 red, 1 blue
    const cv::Scalar colour(255.0 * u, 60.0, 255.0 * (1.0 - u));                // BGR
    const Eigen::Vector2d major = es.eigenvectors().col(1);
    const double angle = std::atan2(major.y(), major.x()) * 180.0 / M_PI;
    const double a = std::max(1.0, d.magnify * d.n_sigma * std::sqrt(ev(1))), b = std::max(1.0, d.magnify * d.n_sigma * std::sqrt(ev(0)));
    const cv::Point2f c(static_cast<float>(e.uv.x()), static_cast<float>(e.uv.y()));
    cv::ellipse(canvas, cv::RotatedRect(c, cv::Size2f(static_cast<float>(2 * a), static_cast<float>(2 * b)), static_cast<float>(angle)), colour, 1,
                cv::LINE_AA);
    cv::circle(canvas, c, 1, colour, -1, cv::LINE_AA);
  }
  // Legend: the colour ramp from sigma_red to sigma_blue.
  const int x0 = 8, y0 = canvas.rows - 22, w = 160;
  for (int i = 0; i < w; ++i) {
    const double u = static_cast<double>(i) / (w - 1);
    cv::line(canvas, cv::Point(x0 + i, y0), cv::Point(x0 + i, y0 + 10), cv::Scalar(255.0 * u, 60.0, 255.0 * (1.0 - u)));
  }
  char legend[160];
  std::snprintf(legend, sizeof legend, "sigma %.2g px .. %.2g px (ellipses %.3g sigma, x%.0f)", d.sigma_red, d.sigma_blue, d.n_sigma, d.magnify);
  cv::putText(canvas, legend, cv::Point(x0 + w + 6, y0 + 10), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 255, 255), 1, cv::LINE_AA);
  if (!d.caption.empty())
    cv::putText(canvas, d.caption, cv::Point(8, 18), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 255, 255), 1, cv::LINE_AA);
  detail::write_image(png, canvas);
}

}  // namespace sulvio

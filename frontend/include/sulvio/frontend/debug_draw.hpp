// Debug pictures of what an uncertainty learner claims (like Fig. 1 of Choi et al.): on a camera
// image, each observation's pixel covariance as an ellipse, coloured by its size.
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <string>
#include <vector>

#include "sulvio/core/image.hpp"

namespace sulvio {

struct PixelEllipse {
  Eigen::Vector2d uv = Eigen::Vector2d::Zero();              ///< centre, px
  Eigen::Matrix2d covariance = Eigen::Matrix2d::Identity();  ///< px^2 (the inverse of the learner's Omega)
};

struct EllipseDrawing {
  double n_sigma = 2.4477;    ///< the 95% contour of a 2D Gaussian
  double magnify = 10.0;      ///< the ellipse's axes are drawn this many times their size (sub-pixel sigmas otherwise vanish)
  double sigma_red = 0.1;     ///< px: at and below, red (reliable)
  double sigma_blue = 1.0;    ///< px: at and above, blue (uncertain); log scale between
  std::string caption;        ///< written in the top-left corner
};

/// Write `image` (grey) with the ellipses in colour to png. The colour of an ellipse is that of its
/// geometric-mean sigma, det(C)^(1/4). Throws IoError naming the file if it cannot be written.
void write_ellipse_image(const std::filesystem::path& png, const GrayImage& image, const std::vector<PixelEllipse>& ellipses,
                         const EllipseDrawing& drawing = {});

}  // namespace sulvio

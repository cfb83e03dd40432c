// Renders one camera of the rig: every pixel is undistorted to a ray through the calibration's own
// model (so the images carry the real distortion), the ray meets the scene, and the surface texture
// is sampled trilinearly at the level of detail of the pixel's footprint (mip-mapping against
// aliasing; optionally anisotropic, and with the pixel's area integrated at edges, see
// PhotometricOptions). Then, in order: motion blur, the lens' point-spread function, vignetting, exposure gain,
// sensor noise, 8-bit quantization. The vehicle's body (fixed to the camera) is drawn in front of the
// scene and neither blurred by the motion nor blurred into the scene.
//
// Motion blur averages the sharp image along each pixel's image motion during the exposure. The
// motion is linearized per 16 x 16 tile as flow(p) = f_rot + f_trans / depth(p) (f_rot: the motion of a
// point at infinity, f_trans: the extra motion of a point at 1 m), which keeps depth discontinuities
// and costs a few bilinear samples per pixel; occlusion changes within the exposure are ignored.
#pragma once

#include <cstdint>
#include <vector>

#include "sim/scene.hpp"
#include "sulvio/core/camera.hpp"
#include "sulvio/core/image.hpp"
#include "sulvio/core/se3.hpp"

namespace sulvio::sim {

struct PhotometricOptions {
  double white_dn = 215.0;        ///< DN of radiance 1 at gain 1, no vignetting
  double vignetting = 0.0;        ///< fraction of brightness lost at the image's most oblique pixel (cos^4 law)
  double read_noise_dn = 0.0;     ///< sensor noise: variance = read^2 + shot * DN
  double shot_noise_dn = 0.0;     ///< DN per unit of shot-noise variance
  double psf_sigma_px = 0.0;       ///< the lens: Gaussian point-spread function (0: none)
  int max_blur_samples = 16;
  double blur_step_px = 1.0;      ///< samples along the motion are at most this far apart (the sharp image is already mip-filtered)
  /// The pixel's area, where one ray per pixel aliases (0 and 1: one ray per pixel and an isotropic
  /// texture footprint, as the presets easy to hard render). A pixel at an edge (a depth step, a
  /// radiance step, or the scene's border against nothing, with a 4-neighbour) becomes the mean of
  /// edge_samples^2 rays spread evenly over its area (on the image's border, over its inner half);
  /// a texture seen obliquely is averaged along the footprint's long axis with up to
  /// anisotropic_samples trilinear samples.
  int edge_samples = 0;
  double edge_radiance_step = 0.15;  ///< radiance difference (white = 1) that marks an edge
  double edge_depth_step = 0.03;     ///< relative range difference that marks a depth step
  int anisotropic_samples = 1;
};

/// Camera poses at the start, middle and end of the exposure (T_w_c). The frame's timestamp is the
/// middle; the sharp image and the truth API use it.
struct ExposurePoses {
  SE3 start, mid, end;
};

struct RenderTimings {
  double raycast_ms = 0.0;  ///< ray-scene intersection and texture sampling
  double blur_ms = 0.0;
  double photometric_ms = 0.0;
};

class CameraRenderer {
 public:
  /// body: the vehicle's body in view (off by default), T_b_c: this camera's pose in the body frame.
  /// vignetting_centre_px: where this camera's vignetting is centred, px from its principal point (x
  /// right, y down): the cos^4 law holds about the ray through that pixel. A lens or sensor mounted
  /// slightly off-centre; two cameras whose centres differ see the same point's brightness in a ratio
  /// that varies across the image. Zero: about the optical axis.
  CameraRenderer(const CameraModel& camera, const PhotometricOptions& options, const VehicleBody& body = {}, const SE3& T_b_c = SE3(),
                 const Vec2& vignetting_centre_px = Vec2::Zero());

  /// Render at exposure gain `gain` (1: nominal); noise_seed selects the noise (same seed, same bytes).
  /// body_gain multiplies the vehicle body's radiance alone (its flicker), before the gain.
  /// range_m, if given, receives the range along each pixel's ray at the middle pose (0: no surface).
  void render(const Scene& scene, const TextureBank& bank, const ExposurePoses& poses, double gain, std::uint64_t noise_seed,
              GrayImage* image, std::vector<float>* range_m = nullptr, RenderTimings* timings = nullptr, double body_gain = 1.0) const;

  /// Radiance before blur and photometric effects (for tests and the blur check); the vehicle body at
  /// its own radiance, without render()'s body_gain (its flicker).
  void render_sharp(const Scene& scene, const TextureBank& bank, const SE3& T_w_c, std::vector<float>* radiance,
                    std::vector<float>* range_m) const;

  int width() const { return w_; }
  int height() const { return h_; }
  /// The vignetting factor of pixel (x, y) (1: none).
  float vignette(int x, int y) const { return vignette_[static_cast<std::size_t>(y * w_ + x)]; }
  /// Whether the vehicle's body covers pixel index i (y * width + x).
  bool body_pixel(std::size_t i) const { return !body_range_.empty() && body_range_[i] > 0.0f; }

 private:
  /// Pixels that differ from a 4-neighbour by a depth step or a radiance step (options), or that see
  /// the scene where the neighbour sees nothing; the vehicle's body is left out.
  std::vector<char> edge_pixels(const std::vector<float>& range, const std::vector<float>& radiance) const;
  /// The unit ray through (x, y) (pixels, centres at integers), interpolated between the 4 nearest
  /// pixel rays (the distortion varies slowly over a pixel); false where one of them is invalid.
  /// (x, y) is clamped to the outermost pixel centres: the border pixels' outer subsamples fall on
  /// their centre line.
  bool bearing_at(double x, double y, Vec3* b) const;

  static constexpr int kTile = 16;
  struct Tile {
    Vec3 axis_c;        ///< unit ray of the tile centre
    double cos_half, sin_half;  ///< half-angle of the cone containing every pixel ray of the tile
  };
  const CameraModel& cam_;
  PhotometricOptions opt_;
  int w_, h_, tiles_x_, tiles_y_;
  std::vector<Vec3> bearing_;       ///< unit rays, camera frame (zero where the model is invalid)
  std::vector<float> pixel_angle_;  ///< rad, square root of the pixel's solid angle
  std::vector<float> vignette_;
  std::vector<float> body_range_, body_radiance_;  ///< where the vehicle's body covers a pixel (range > 0); empty: nowhere
  std::vector<Tile> tiles_;
};

}  // namespace sulvio::sim

#include "sim/renderer.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "sim/random.hpp"
#include "sulvio/core/assert.hpp"

namespace sulvio::sim {
namespace {

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

}  // namespace

CameraRenderer::CameraRenderer(const CameraModel& camera, const PhotometricOptions& options, const VehicleBody& body, const SE3& T_b_c,
                               const Vec2& vignetting_centre_px)
    : cam_(camera), opt_(options), w_(camera.width()), h_(camera.height()) {
  SULVIO_ASSERT(w_ > 0 && h_ > 0, "camera without an image size");
  SULVIO_ASSERT(opt_.vignetting >= 0.0 && opt_.vignetting < 1.0 && opt_.max_blur_samples >= 1 && opt_.blur_step_px > 0.0 && opt_.edge_samples >= 0 &&
                    opt_.anisotropic_samples >= 1,
                "bad photometric options");
  SULVIO_ASSERT(w_ >= 2 && h_ >= 2, "the renderer needs images of at least 2 x 2 pixels");
  const std::size_t n = static_cast<std::size_t>(w_) * static_cast<std::size_t>(h_);
  bearing_.assign(n, Vec3::Zero());
  for (int y = 0; y < h_; ++y)
    for (int x = 0; x < w_; ++x) {
      Vec3 b;
      if (cam_.unproject(Vec2(x, y), &b)) bearing_[static_cast<std::size_t>(y * w_ + x)] = b.normalized();
    }
  auto B = [&](int x, int y) -> const Vec3& { return bearing_[static_cast<std::size_t>(std::clamp(y, 0, h_ - 1) * w_ + std::clamp(x, 0, w_ - 1))]; };
  pixel_angle_.assign(n, 0.0f);
  std::vector<float> extent(n, 0.0f);  // the pixel's larger angular side, for the tiles' margin
  vignette_.assign(n, 1.0f);
  // The vignetting's axis: the optical axis, or the ray through the displaced centre.
  Vec3 vig_axis(0.0, 0.0, 1.0);
  const bool displaced = !vignetting_centre_px.isZero(0.0);
  if (displaced) {
    Vec2 pp;
    Vec3 a;
    SULVIO_ASSERT(cam_.project(vig_axis, &pp) && cam_.unproject(pp + vignetting_centre_px, &a),
                  "the vignetting's centre is outside the camera's image");
    vig_axis = a.normalized();
  }
  auto cos_axis = [&](const Vec3& b) { return displaced ? b.dot(vig_axis) : b.z(); };  // b.z() exactly, as before the centre could move
  double cos4_min = 1.0;
  for (int y = 0; y < h_; ++y)
    for (int x = 0; x < w_; ++x) {
      const Vec3& b = B(x, y);
      if (b.isZero()) continue;
      const double ax = (B(x + 1, y) - B(x - 1, y)).norm() / (x == 0 || x == w_ - 1 ? 1.0 : 2.0);
      const double ay = (B(x, y + 1) - B(x, y - 1)).norm() / (y == 0 || y == h_ - 1 ? 1.0 : 2.0);
      pixel_angle_[static_cast<std::size_t>(y * w_ + x)] = static_cast<float>(std::sqrt(ax * ay));
      extent[static_cast<std::size_t>(y * w_ + x)] = static_cast<float>(std::max(ax, ay));
      cos4_min = std::min(cos4_min, std::pow(cos_axis(b), 4));
    }
  for (std::size_t i = 0; i < n; ++i)
    if (!bearing_[i].isZero() && cos4_min < 1.0)
      vignette_[i] = static_cast<float>(1.0 - opt_.vignetting * (1.0 - std::pow(cos_axis(bearing_[i]), 4)) / (1.0 - cos4_min));
  if (body.enabled()) {
    body_range_.assign(n, 0.0f);
    body_radiance_.assign(n, 0.0f);
    for (std::size_t i = 0; i < n; ++i)
      if (!bearing_[i].isZero())
        if (const auto hit = body.intersect(T_b_c.translation(), T_b_c.so3() * bearing_[i])) {
          body_range_[i] = static_cast<float>(hit->t);
          body_radiance_[i] = static_cast<float>(hit->radiance);
        }
  }
  // Tiles: a cone around the centre ray that contains every pixel ray of the tile.
  tiles_x_ = (w_ + kTile - 1) / kTile;
  tiles_y_ = (h_ + kTile - 1) / kTile;
  tiles_.resize(static_cast<std::size_t>(tiles_x_ * tiles_y_));
  for (int ty = 0; ty < tiles_y_; ++ty)
    for (int tx = 0; tx < tiles_x_; ++tx) {
      const int x0 = tx * kTile, y0 = ty * kTile, x1 = std::min(w_, x0 + kTile), y1 = std::min(h_, y0 + kTile);
      Vec3 axis = Vec3::Zero();
      for (int y = y0; y < y1; ++y)
        for (int x = x0; x < x1; ++x) axis += B(x, y);
      Tile& t = tiles_[static_cast<std::size_t>(ty * tiles_x_ + tx)];
      t.axis_c = axis.isZero() ? Vec3(0, 0, 1) : axis.normalized();
      double half = 0.0;
      for (int y = y0; y < y1; ++y)
        for (int x = x0; x < x1; ++x)
          if (!B(x, y).isZero()) half = std::max(half, std::acos(std::clamp(B(x, y).dot(t.axis_c), -1.0, 1.0)));
      half += 1e-3;  // margin for rounding
      if (opt_.edge_samples > 1) {
        // The rays of edge supersampling leave the pixel centres by up to 0.71 of a pixel's side.
        float px = 0.0f;
        for (int y = y0; y < y1; ++y)
          for (int x = x0; x < x1; ++x) px = std::max(px, extent[static_cast<std::size_t>(y * w_ + x)]);
        half += 0.75 * px;
      }
      t.cos_half = std::cos(half);
      t.sin_half = std::sin(half);
    }
}

void CameraRenderer::render_sharp(const Scene& scene, const TextureBank& bank, const SE3& T_w_c, std::vector<float>* radiance,
                                  std::vector<float>* range_m) const {
  const std::size_t n = static_cast<std::size_t>(w_) * static_cast<std::size_t>(h_);
  radiance->assign(n, 0.0f);
  if (range_m) range_m->assign(n, 0.0f);
  const Eigen::Matrix3d R = T_w_c.so3().matrix();
  const Vec3 o = T_w_c.translation();
  // Culling spheres of the boxes in the camera frame, for the per-tile cone test.
  const int objects = scene.objects();
  struct Sphere {
    Vec3 dir;
    double cos_b, sin_b;
    bool always;
    int object;
  };
  std::vector<Sphere> spheres;
  spheres.reserve(scene.culling_spheres().size());
  for (const Scene::Sphere& c : scene.culling_spheres()) {
    const Vec3 v = R.transpose() * (c.center - o);
    const double dist = v.norm();
    Sphere s;
    s.always = dist <= c.radius * 1.0001;
    s.dir = s.always ? Vec3::Zero() : Vec3(v / dist);
    s.sin_b = s.always ? 1.0 : c.radius / dist;
    s.cos_b = std::sqrt(std::max(0.0, 1.0 - s.sin_b * s.sin_b));
    s.object = c.object;
    spheres.push_back(s);
  }
  std::vector<int> list;
  std::vector<char> listed(static_cast<std::size_t>(objects), 0);
  list.reserve(static_cast<std::size_t>(objects));
  // The objects whose culling spheres meet a tile's cone.
  auto cull = [&](const Tile& t) {
    for (int k : list) listed[static_cast<std::size_t>(k)] = 0;
    list.clear();
    for (const Sphere& s : spheres) {
      if (listed[static_cast<std::size_t>(s.object)]) continue;
      // Inside the cone widened by the sphere's angular radius: angle(dir, axis) <= half + beta.
      if (s.always || s.dir.dot(t.axis_c) >= t.cos_half * s.cos_b - t.sin_half * s.sin_b) {
        list.push_back(s.object);
        listed[static_cast<std::size_t>(s.object)] = 1;
      }
    }
  };
  const int aniso = opt_.anisotropic_samples;
  const int k = opt_.edge_samples;
  std::vector<float> own_range;  // the edge test needs the ranges even when the caller does not
  std::vector<float>& range = range_m ? *range_m : own_range;
  if (!range_m && k > 1) own_range.assign(n, 0.0f);
  const bool ranges = range_m || k > 1;
  Scene::PatchCache cache;
  for (int ty = 0; ty < tiles_y_; ++ty)
    for (int tx = 0; tx < tiles_x_; ++tx) {
      cull(tiles_[static_cast<std::size_t>(ty * tiles_x_ + tx)]);
      const int x0 = tx * kTile, y0 = ty * kTile, x1 = std::min(w_, x0 + kTile), y1 = std::min(h_, y0 + kTile);
      for (int y = y0; y < y1; ++y)
        for (int x = x0; x < x1; ++x) {
          const std::size_t i = static_cast<std::size_t>(y * w_ + x);
          const Vec3& b = bearing_[i];
          if (b.isZero()) continue;
          if (body_pixel(i)) {
            (*radiance)[i] = body_radiance_[i];
            if (ranges) range[i] = body_range_[i];
            continue;
          }
          const Vec3 d = R * b;
          const auto hit = scene.intersect(o, d, list.data(), static_cast<int>(list.size()));
          if (!hit) continue;
          (*radiance)[i] = static_cast<float>(scene.radiance(bank, hit->face, hit->p_w, d, hit->t * pixel_angle_[i], &cache, aniso));
          if (ranges) range[i] = static_cast<float>(hit->t);
        }
    }
  if (k < 2) return;
  // The pixel's area at edges: the mean of k x k rays spread evenly over the pixel, each sampling
  // the texture at its share of the footprint.
  const std::vector<char> edge = edge_pixels(range, *radiance);
  for (int ty = 0; ty < tiles_y_; ++ty)
    for (int tx = 0; tx < tiles_x_; ++tx) {
      const int x0 = tx * kTile, y0 = ty * kTile, x1 = std::min(w_, x0 + kTile), y1 = std::min(h_, y0 + kTile);
      bool any = false;
      for (int y = y0; y < y1 && !any; ++y)
        for (int x = x0; x < x1 && !any; ++x) any = edge[static_cast<std::size_t>(y * w_ + x)] != 0;
      if (!any) continue;
      cull(tiles_[static_cast<std::size_t>(ty * tiles_x_ + tx)]);
      for (int y = y0; y < y1; ++y)
        for (int x = x0; x < x1; ++x) {
          const std::size_t i = static_cast<std::size_t>(y * w_ + x);
          if (!edge[i]) continue;
          double sum = 0.0;
          int rays = 0;
          for (int sy = 0; sy < k; ++sy)
            for (int sx = 0; sx < k; ++sx) {
              Vec3 b;
              if (!bearing_at(x + (sx + 0.5) / k - 0.5, y + (sy + 0.5) / k - 0.5, &b)) continue;
              ++rays;
              const Vec3 d = R * b;
              if (const auto hit = scene.intersect(o, d, list.data(), static_cast<int>(list.size())))
                sum += scene.radiance(bank, hit->face, hit->p_w, d, hit->t * pixel_angle_[i] / k, &cache, aniso);
            }
          if (rays > 0) (*radiance)[i] = static_cast<float>(sum / rays);
        }
    }
}

std::vector<char> CameraRenderer::edge_pixels(const std::vector<float>& range, const std::vector<float>& radiance) const {
  const std::size_t n = static_cast<std::size_t>(w_) * static_cast<std::size_t>(h_), W = static_cast<std::size_t>(w_);
  const float rstep = static_cast<float>(opt_.edge_radiance_step), dstep = static_cast<float>(opt_.edge_depth_step);
  // The body is left out: it is drawn whole, and does not move in the image.
  auto differ = [&](std::size_t i, std::size_t j) {
    if (body_pixel(i) || body_pixel(j) || bearing_[i].isZero() || bearing_[j].isZero()) return false;
    if ((range[i] > 0.0f) != (range[j] > 0.0f)) return true;
    return std::abs(radiance[i] - radiance[j]) > rstep || std::abs(range[i] - range[j]) > dstep * std::min(range[i], range[j]);
  };
  std::vector<char> edge(n, 0);
  for (int y = 0; y < h_; ++y)
    for (int x = 0; x < w_; ++x) {
      const std::size_t i = static_cast<std::size_t>(y) * W + static_cast<std::size_t>(x);
      if (x + 1 < w_ && differ(i, i + 1)) edge[i] = edge[i + 1] = 1;
      if (y + 1 < h_ && differ(i, i + W)) edge[i] = edge[i + W] = 1;
    }
  return edge;
}

bool CameraRenderer::bearing_at(double x, double y, Vec3* b) const {
  const std::size_t W = static_cast<std::size_t>(w_);
  x = std::clamp(x, 0.0, static_cast<double>(w_ - 1));
  y = std::clamp(y, 0.0, static_cast<double>(h_ - 1));
  const int xi = std::min(static_cast<int>(x), w_ - 2), yi = std::min(static_cast<int>(y), h_ - 2);
  const double ax = x - xi, ay = y - yi;
  const std::size_t i = static_cast<std::size_t>(yi) * W + static_cast<std::size_t>(xi);
  const Vec3 &b00 = bearing_[i], &b10 = bearing_[i + 1], &b01 = bearing_[i + W], &b11 = bearing_[i + W + 1];
  if (b00.isZero() || b10.isZero() || b01.isZero() || b11.isZero()) return false;
  *b = ((1.0 - ay) * ((1.0 - ax) * b00 + ax * b10) + ay * ((1.0 - ax) * b01 + ax * b11)).normalized();
  return true;
}

void CameraRenderer::render(const Scene& scene, const TextureBank& bank, const ExposurePoses& poses, double gain, std::uint64_t noise_seed,
                            GrayImage* image, std::vector<float>* range_out, RenderTimings* timings, double body_gain) const {
  auto t0 = Clock::now();
  std::vector<float> sharp, range;
  render_sharp(scene, bank, poses.mid, &sharp, &range);
  if (body_gain != 1.0)
    for (std::size_t i = 0; i < sharp.size(); ++i)
      if (body_pixel(i)) sharp[i] *= static_cast<float>(body_gain);
  if (timings) timings->raycast_ms += ms_since(t0);

  // Motion blur (see the header): per tile, flow = f_rot + f_trans / range.
  t0 = Clock::now();
  std::vector<float> blurred = sharp;
  const SE3 T_s_m = poses.start.inverse() * poses.mid, T_e_m = poses.end.inverse() * poses.mid;
  const bool moving = !(T_s_m.log().isZero(0.0) && T_e_m.log().isZero(0.0));
  if (moving) {
    // Bilinear at (x, y) with the top-left texel (xi, yi) given; `sample` clamps to the image first.
    auto bilinear = [&](double x, double y, int xi, int yi) {
      const float ax = static_cast<float>(x - xi), ay = static_cast<float>(y - yi);
      const float* p = &sharp[static_cast<std::size_t>(yi * w_ + xi)];
      const float top = p[0] + ax * (p[1] - p[0]), bot = p[w_] + ax * (p[w_ + 1] - p[w_]);
      return top + ay * (bot - top);
    };
    auto sample = [&](double x, double y) {
      x = std::clamp(x, 0.0, static_cast<double>(w_ - 1));
      y = std::clamp(y, 0.0, static_cast<double>(h_ - 1));
      return bilinear(x, y, std::min(static_cast<int>(x), w_ - 2), std::min(static_cast<int>(y), h_ - 2));
    };
    auto on_body = [&](double x, double y) {
      if (body_range_.empty()) return false;  // no body: no rounding on the blur's hot path
      const int xi = std::clamp(static_cast<int>(std::lround(x)), 0, w_ - 1), yi = std::clamp(static_cast<int>(std::lround(y)), 0, h_ - 1);
      return body_pixel(static_cast<std::size_t>(yi * w_ + xi));
    };
    for (int ty = 0; ty < tiles_y_; ++ty)
      for (int tx = 0; tx < tiles_x_; ++tx) {
        const Vec3& a = tiles_[static_cast<std::size_t>(ty * tiles_x_ + tx)].axis_c;
        Vec2 u0, u1, v0, v1;
        // A point at infinity along the axis moves by rotation only; a point at 1 m adds translation.
        if (!cam_.project(T_s_m.so3() * a, &u0) || !cam_.project(T_e_m.so3() * a, &u1) || !cam_.project(T_s_m * a, &v0) ||
            !cam_.project(T_e_m * a, &v1))
          continue;
        const Vec2 f_rot = u1 - u0, f_trans = (v1 - v0) - f_rot;
        const int x0 = tx * kTile, y0 = ty * kTile, x1 = std::min(w_, x0 + kTile), y1 = std::min(h_, y0 + kTile);
        for (int y = y0; y < y1; ++y)
          for (int x = x0; x < x1; ++x) {
            const std::size_t i = static_cast<std::size_t>(y * w_ + x);
            if (range[i] <= 0.0f || body_pixel(i)) continue;  // the body moves with the camera
            const Vec2 f = f_rot + f_trans / static_cast<double>(range[i]);
            const double len = f.norm();
            if (len < 0.25) continue;
            const int ns = std::min(opt_.max_blur_samples, static_cast<int>(std::ceil(len / opt_.blur_step_px)) + 1);
            const double hx = 0.5 * std::abs(f.x()), hy = 0.5 * std::abs(f.y());
            const bool inside = x - hx >= 0.0 && y - hy >= 0.0 && x + hx < w_ - 1 && y + hy < h_ - 1;
            float acc = 0.0f;
            int used = 0;
            const double step = 1.0 / (ns - 1);
            for (int k = 0; k < ns; ++k) {
              const double s = k * step - 0.5;
              const double sx = x + s * f.x(), sy = y + s * f.y();
              // The body does not move across the scene: samples that land on it are left out.
              if (on_body(sx, sy)) continue;
              // Inside the image no clamping is needed.
              acc += inside ? bilinear(sx, sy, static_cast<int>(sx), static_cast<int>(sy)) : sample(sx, sy);
              ++used;
            }
            if (used > 0) blurred[i] = acc / static_cast<float>(used);
          }
      }
  }
  // The lens: a Gaussian point-spread function, separable, edges clamped.
  if (opt_.psf_sigma_px > 0.0) {
    const int r = static_cast<int>(std::ceil(3.0 * opt_.psf_sigma_px));
    std::vector<float> k(static_cast<std::size_t>(2 * r + 1));
    float ksum = 0.0f;
    for (int i = -r; i <= r; ++i) ksum += k[static_cast<std::size_t>(i + r)] = static_cast<float>(std::exp(-0.5 * i * i / (opt_.psf_sigma_px * opt_.psf_sigma_px)));
    for (float& v : k) v /= ksum;
    std::vector<float> tmp(blurred.size());
    for (int y = 0; y < h_; ++y)
      for (int x = 0; x < w_; ++x) {
        float acc = 0.0f;
        for (int i = -r; i <= r; ++i) acc += k[static_cast<std::size_t>(i + r)] * blurred[static_cast<std::size_t>(y * w_ + std::clamp(x + i, 0, w_ - 1))];
        tmp[static_cast<std::size_t>(y * w_ + x)] = acc;
      }
    for (int y = 0; y < h_; ++y)
      for (int x = 0; x < w_; ++x) {
        float acc = 0.0f;
        for (int i = -r; i <= r; ++i) acc += k[static_cast<std::size_t>(i + r)] * tmp[static_cast<std::size_t>(std::clamp(y + i, 0, h_ - 1) * w_ + x)];
        blurred[static_cast<std::size_t>(y * w_ + x)] = acc;
      }
  }
  if (timings) timings->blur_ms += ms_since(t0);

  // Vignetting, gain, noise (variance read^2 + shot * DN), quantization.
  t0 = Clock::now();
  image->width = w_;
  image->height = h_;
  image->pixels.resize(blurred.size());
  const float white = static_cast<float>(opt_.white_dn * gain);
  const float read2 = static_cast<float>(opt_.read_noise_dn * opt_.read_noise_dn), shot = static_cast<float>(opt_.shot_noise_dn);
  const bool noisy = read2 > 0.0f || shot > 0.0f;
  const std::uint64_t base = mix64(noise_seed);
  for (std::size_t i = 0; i < blurred.size(); i += 4) {
    float n[4] = {0.0f, 0.0f, 0.0f, 0.0f};
    if (noisy) normal4(base + i, n);
    for (std::size_t k = 0; k < 4 && i + k < blurred.size(); ++k) {
      float dn = white * vignette_[i + k] * blurred[i + k];
      if (noisy) dn += std::sqrt(read2 + shot * std::max(dn, 0.0f)) * n[k];
      image->pixels[i + k] = static_cast<std::uint8_t>(std::clamp(dn, 0.0f, 255.0f) + 0.5f);  // round half up
    }
  }
  if (timings) timings->photometric_ms += ms_since(t0);
  if (range_out) *range_out = std::move(range);
}

}  // namespace sulvio::sim

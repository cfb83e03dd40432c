#include "sim/texture.hpp"

#include <algorithm>
#include <cmath>

#include "sim/random.hpp"
#include "sulvio/core/assert.hpp"

namespace sulvio::sim {
namespace {

struct Canvas {
  int n;
  std::vector<float> px;
  explicit Canvas(int size, float fill = 0.5f) : n(size), px(static_cast<std::size_t>(size) * static_cast<std::size_t>(size), fill) {}
  float& at(int x, int y) {
    const int m = n - 1;  // power of two: wrap with a mask
    return px[static_cast<std::size_t>(y & m) * static_cast<std::size_t>(n) + static_cast<std::size_t>(x & m)];
  }
  void rect(int x0, int y0, int w, int h, float v) {
    for (int y = y0; y < y0 + h; ++y)
      for (int x = x0; x < x0 + w; ++x) at(x, y) = v;
  }
  void disc(double cx, double cy, double r, float v) {
    const int x0 = static_cast<int>(std::floor(cx - r)), x1 = static_cast<int>(std::ceil(cx + r));
    const int y0 = static_cast<int>(std::floor(cy - r)), y1 = static_cast<int>(std::ceil(cy + r));
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) {
        const double dx = x + 0.5 - cx, dy = y + 0.5 - cy;
        if (dx * dx + dy * dy <= r * r) at(x, y) = v;
      }
  }
  void normalize(float lo_target, float hi_target) {
    const auto [lo, hi] = std::minmax_element(px.begin(), px.end());
    const float a = *lo, b = *hi;
    if (b - a < 1e-12f) return;
    for (float& p : px) p = lo_target + (hi_target - lo_target) * (p - a) / (b - a);
  }
};

/// Tileable value noise with lattice period `period` texels (divides n), smoothstep interpolation.
/// Periods may differ along x and y (anisotropic noise); both divide n.
void add_value_noise(Canvas& c, int period, int period_y, float amplitude, std::uint64_t seed) {
  const int cells = std::max(1, c.n / period), cells_y = std::max(1, c.n / period_y);
  std::vector<float> lattice(static_cast<std::size_t>(cells) * static_cast<std::size_t>(cells_y));
  Rng rng(seed);
  for (float& v : lattice) v = static_cast<float>(rng.uniform(-1.0, 1.0));
  auto L = [&](int i, int j) {
    i = ((i % cells) + cells) % cells;
    j = ((j % cells_y) + cells_y) % cells_y;
    return lattice[static_cast<std::size_t>(j) * static_cast<std::size_t>(cells) + static_cast<std::size_t>(i)];
  };
  for (int y = 0; y < c.n; ++y) {
    const double fy = (y + 0.5) / period_y;
    const int j = static_cast<int>(std::floor(fy));
    double ty = fy - j;
    ty = ty * ty * (3.0 - 2.0 * ty);
    for (int x = 0; x < c.n; ++x) {
      const double fx = (x + 0.5) / period;
      const int i = static_cast<int>(std::floor(fx));
      double tx = fx - i;
      tx = tx * tx * (3.0 - 2.0 * tx);
      const double top = L(i, j) + tx * (L(i + 1, j) - L(i, j));
      const double bot = L(i, j + 1) + tx * (L(i + 1, j + 1) - L(i, j + 1));
      c.at(x, y) += amplitude * static_cast<float>(top + ty * (bot - top));
    }
  }
}

void add_value_noise(Canvas& c, int period, float amplitude, std::uint64_t seed) { add_value_noise(c, period, period, amplitude, seed); }

void fbm(Canvas& c, int coarsest, int finest, float persistence, std::uint64_t seed) {
  float amp = 1.0f;
  for (int p = coarsest; p >= finest; p /= 2, amp *= persistence) add_value_noise(c, p, amp, hash_combine(seed, static_cast<std::uint64_t>(p)));
}

}  // namespace

std::string to_string(TextureKind k) {
  static const char* names[kTextureKinds] = {"mondrian", "fbm", "dots", "bricks", "checker", "stripes", "smooth", "flat", "grain", "tape"};
  return names[static_cast<int>(k)];
}

std::vector<float> generate_texture(TextureKind kind, int n, std::uint64_t seed) {
  SULVIO_ASSERT(n >= 64 && (n & (n - 1)) == 0, "texture size must be a power of two >= 64");
  Canvas c(n);
  Rng rng(seed);
  switch (kind) {
    case TextureKind::kMondrian: {
      // Rectangles from large to small; each level covers about a quarter of the texture, so every
      // scale keeps visible corners (each octave of the image pyramid finds some).
      for (int s = n / 4; s >= 4; s /= 2) {
        const int count = std::max(1, static_cast<int>(0.25 * (n / s) * (n / s)));
        for (int k = 0; k < count; ++k) {
          const int w = std::max(2, static_cast<int>(s * rng.uniform(0.5, 1.5)));
          const int h = std::max(2, static_cast<int>(s * rng.uniform(0.5, 1.5)));
          // One draw per statement: the order of evaluation of arguments is unspecified.
          const int x = rng.integer(0, n - 1);
          const int y = rng.integer(0, n - 1);
          const auto v = static_cast<float>(rng.uniform());
          c.rect(x, y, w, h, v);
        }
      }
      add_value_noise(c, 4, 0.03f, rng.next());
      break;
    }
    case TextureKind::kFbm:
      fbm(c, n / 8, 2, 0.65f, rng.next());
      break;
    case TextureKind::kDots: {
      c = Canvas(n, 0.35f);
      add_value_noise(c, n / 16, 0.1f, rng.next());
      for (double r = n / 24.0; r >= 1.5; r /= 2.0) {
        const int count = static_cast<int>(0.12 * n * n / (M_PI * r * r));
        for (int k = 0; k < count; ++k) {
          const double x = rng.uniform(0, n);
          const double y = rng.uniform(0, n);
          const double radius = r * rng.uniform(0.6, 1.2);
          const auto v = static_cast<float>(rng.uniform());
          c.disc(x, y, radius, v);
        }
      }
      break;
    }
    case TextureKind::kBricks: {
      const int bh = n / 32, bw = n / 16, mortar = std::max(1, n / 256);
      c = Canvas(n, 0.15f);
      for (int row = 0; row < n / bh; ++row)
        for (int col = 0; col < n / bw; ++col) {
          const int x0 = col * bw + (row % 2) * bw / 2;
          c.rect(x0 + mortar, row * bh + mortar, bw - mortar, bh - mortar, static_cast<float>(rng.uniform(0.55, 0.8)));
        }
      add_value_noise(c, 8, 0.05f, rng.next());
      add_value_noise(c, 2, 0.03f, rng.next());
      break;
    }
    case TextureKind::kChecker: {
      const int s = n / 64;
      for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) c.at(x, y) = ((x / s + y / s) % 2) ? 0.85f : 0.15f;
      add_value_noise(c, 4, 0.04f, rng.next());
      break;
    }
    case TextureKind::kStripes: {
      const double periods = 48.0;
      for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) c.at(x, y) = static_cast<float>(0.5 + 0.4 * std::sin(2.0 * M_PI * periods * (x + 0.5) / n));
      add_value_noise(c, n / 8, 0.1f, rng.next());
      add_value_noise(c, 4, 0.02f, rng.next());
      break;
    }
    case TextureKind::kSmooth:
      fbm(c, n / 4, 16, 0.5f, rng.next());
      break;
    case TextureKind::kGrain: {
      // Fabric, carpet, paint: a fine speckle at 2 texels twice as strong as the mottling at 16
      // texels (the real carpet's weak corners are small and sharp; seen from 2-3 m, as the real
      // room's, a stronger mottling is blotches of 10-20 px that the real carpet and mats do not
      // have), nothing at large scale, and sparse faint marks (stains, stitches, screw heads). With
      // the mottling 6x the speckle, as until version 5 of the record, and the plain contrast refitted
      // to the gradient shares (0.18, then 0.21), the realism table's stereo 'KLT lost' was 0.69 of the
      // real, its temporal KLT losses 0.30 and its tracks of 16-31 frames 0.51 of the real share,
      // against 0.97, 0.47 and 0.70 with the mottling as strong as the speckle (until version 6).
      // Isotropic as the real room's weak surfaces are: in the real V1_01 frames, 7 x 7 windows
      // whose structure tensor's smaller eigenvalue is 2-5 DN^2/px^2 have a median eigenvalue ratio
      // of 2.4 (5-20: 2.1). The grain once stretched 8:1 gave ratios of 10-12: edges, on which
      // corners slide along (the aperture problem) and fail the reference alignment under noise alone.
      add_value_noise(c, 16, 0.15f, rng.next());
      add_value_noise(c, 8, 0.1f, rng.next());
      add_value_noise(c, 2, 0.3f, rng.next());
      // One mark per 128 x 128 texels, 2-8 texels across, 0.15-0.3 from the mean.
      const int marks = n * n / 16384;
      for (int k = 0; k < marks; ++k) {
        const double x = rng.uniform(0, n);
        const double y = rng.uniform(0, n);
        const double radius = rng.uniform(1.0, 4.0);
        const auto v = static_cast<float>(rng.uniform() < 0.5 ? rng.uniform(0.2, 0.35) : rng.uniform(0.65, 0.8));
        c.disc(x, y, radius, v);
      }
      break;
    }
    case TextureKind::kTape: {
      // Black tape with white dashes at every angle, as on the floor of the EuRoC Vicon room (V1_01's
      // frames: strips about 10 cm wide, dashes of about a third by a tenth of the width, a fifth of
      // the tape white). Drawn across 32 texels of the tape's width (Scene::patch_cell): dashes 8-14 by
      // 2.5-4.5 texels, 20% of the area. Every dash end is two strong corners at its own angle, dense
      // along the strip, where the rest of the room has few. Edges anti-aliased by coverage.
      c = Canvas(n, 0.1f);
      add_value_noise(c, 8, 0.02f, rng.next());
      const int count = static_cast<int>(0.2 * n * n / (11.0 * 3.5));
      for (int k = 0; k < count; ++k) {
        const double x = rng.uniform(0, n);
        const double y = rng.uniform(0, n);
        const double half_l = 0.5 * rng.uniform(8.0, 14.0);
        const double half_w = 0.5 * rng.uniform(2.5, 4.5);
        const double a = rng.uniform(0.0, M_PI);
        const auto v = static_cast<float>(rng.uniform(0.85, 0.97));
        const double ca = std::cos(a), sa = std::sin(a);
        const int r = static_cast<int>(std::ceil(half_l)) + 1;
        constexpr double kHalfDiagonal = 0.7072;  // a texel lies within this of its centre
        for (int yy = static_cast<int>(y) - r; yy <= static_cast<int>(y) + r; ++yy)
          for (int xx = static_cast<int>(x) - r; xx <= static_cast<int>(x) + r; ++xx) {
            // The texel's centre in the dash's frame: wholly outside or inside it needs no samples.
            const double cx = xx + 0.5 - x, cy = yy + 0.5 - y;
            const double cu = std::abs(cx * ca + cy * sa), cv = std::abs(-cx * sa + cy * ca);
            if (cu > half_l + kHalfDiagonal || cv > half_w + kHalfDiagonal) continue;
            int inside = 16;  // of 4 x 4 points in the texel
            if (cu > half_l - kHalfDiagonal || cv > half_w - kHalfDiagonal) {
              inside = 0;
              for (int s = 0; s < 16; ++s) {
                const double dx = xx + (s % 4 + 0.5) / 4.0 - x, dy = yy + (s / 4 + 0.5) / 4.0 - y;
                inside += std::abs(dx * ca + dy * sa) <= half_l && std::abs(-dx * sa + dy * ca) <= half_w;
              }
            }
            if (inside > 0) c.at(xx, yy) += (v - c.at(xx, yy)) * static_cast<float>(inside) / 16.0f;
          }
      }
      break;
    }
    case TextureKind::kFlat:
      add_value_noise(c, n / 4, 0.05f, rng.next());
      add_value_noise(c, 2, 0.01f, rng.next());
      break;
  }
  if (kind == TextureKind::kFbm || kind == TextureKind::kSmooth) c.normalize(0.05f, 0.95f);
  for (float& p : c.px) p = std::clamp(p, 0.0f, 1.0f);
  return std::move(c.px);
}

MipTexture::MipTexture(int size, std::vector<float> level0) : size_(size) {
  SULVIO_ASSERT(level0.size() == static_cast<std::size_t>(size) * static_cast<std::size_t>(size), "texture size mismatch");
  // Build the pyramid in float, then store every level as 8-bit.
  std::vector<std::vector<float>> rows{std::move(level0)};
  for (int s = size / 2; s >= 1; s /= 2) {
    const std::vector<float>& f = rows.back();
    const int fs = s * 2;
    std::vector<float> c(static_cast<std::size_t>(s) * static_cast<std::size_t>(s));
    for (int y = 0; y < s; ++y)
      for (int x = 0; x < s; ++x) {
        const std::size_t i = static_cast<std::size_t>(2 * y) * static_cast<std::size_t>(fs) + static_cast<std::size_t>(2 * x);
        c[static_cast<std::size_t>(y) * static_cast<std::size_t>(s) + static_cast<std::size_t>(x)] =
            0.25f * (f[i] + f[i + 1] + f[i + static_cast<std::size_t>(fs)] + f[i + static_cast<std::size_t>(fs) + 1]);
      }
    rows.push_back(std::move(c));
  }
  for (std::size_t l = 0; l < rows.size(); ++l) {
    const int s = size >> l;
    std::vector<std::uint8_t> texels(rows[l].size());
    for (int y = 0; y < s; ++y)
      for (int x = 0; x < s; ++x) {
        const float v = rows[l][static_cast<std::size_t>(y) * static_cast<std::size_t>(s) + static_cast<std::size_t>(x)];
        texels[index(static_cast<int>(l), x, y)] = static_cast<std::uint8_t>(std::clamp(v, 0.0f, 1.0f) * 255.0f + 0.5f);
      }
    levels_.push_back(std::move(texels));
  }
}

TextureBank::TextureBank(std::uint64_t seed, int size) : size_(size) {
  for (int k = 0; k < kTextureKinds; ++k)
    textures_[static_cast<std::size_t>(k)] =
        std::make_unique<MipTexture>(size, generate_texture(static_cast<TextureKind>(k), size, hash_combine(seed, static_cast<std::uint64_t>(k))));
}

}  // namespace sulvio::sim

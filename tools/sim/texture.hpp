// Procedural, tileable, mip-mapped textures for the simulator's surfaces. Each texture of the bank
// is generated from a seed (deterministic) at N x N texels with N a power of two, values in [0, 1]
// around a mean of 0.5, and is sampled trilinearly with wrap-around: the level of detail comes from
// the pixel's footprint on the surface, so that distant surfaces are filtered rather than aliased.
//
// The kinds differ in what a feature tracker finds on them, so that feature quality varies across
// an image: corners at every scale (Mondrian rectangles, dots), blobs without sharp corners (fBm
// noise), repetitive patterns (bricks, checkers), edges only (stripes: aperture problem) and almost
// nothing (flat).
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace sulvio::sim {

enum class TextureKind : int { kMondrian = 0, kFbm, kDots, kBricks, kChecker, kStripes, kSmooth, kFlat, kGrain, kTape };
/// kGrain (isotropic mottling and sparse faint marks, without large-scale structure: fabric, carpet,
/// paint) and kTape (black with white dashes at every angle: the floor tape of the EuRoC Vicon room)
/// are drawn only where materials are on (SceneMaterials); the patch draws choose among the first kPatchKinds.
inline constexpr int kTextureKinds = 10;
inline constexpr int kPatchKinds = 8;
std::string to_string(TextureKind k);

class MipTexture {
 public:
  /// Level 0 is `size` x `size` (a power of two), values in [0, 1]; each further level averages 2 x 2
/// texels. Stored as 8-bit.
  MipTexture(int size, std::vector<float> level0);

  int size() const { return size_; }
  int levels() const { return static_cast<int>(levels_.size()); }
  /// Texel (x, y) of a level, with wrap-around.
  float texel(int level, int x, int y) const {
    const int m = (size_ >> level) - 1;
    return kScale * levels_[static_cast<std::size_t>(level)][index(level, x & m, y & m)];
  }
  /// Trilinear sample at texel coordinates (u, v) of level 0 (texel centres at integer + 0.5) and
  /// level of detail lod (0: level 0; clamped to the coarsest level).
  float sample(double u, double v, double lod) const {
    const int last = levels() - 1;
    if (lod <= 0.0) return bilinear(0, u, v);
    if (lod >= last) return kScale * levels_.back()[0];
    const int l0 = static_cast<int>(lod);
    const float f = static_cast<float>(lod - l0);
    const float a = bilinear(l0, u, v);
    if (f < 1e-3f) return a;
    return a + f * (bilinear(l0 + 1, u, v) - a);
  }

 private:
  float bilinear(int level, double u, double v) const {
    const float scale = 1.0f / static_cast<float>(1 << level);
    const float x = static_cast<float>(u) * scale - 0.5f, y = static_cast<float>(v) * scale - 0.5f;
    const float fx = std::floor(x), fy = std::floor(y);
    const int m = (size_ >> level) - 1;
    // Wrap with the mask (two's complement keeps negative coordinates periodic).
    const int x0 = static_cast<int>(static_cast<std::int64_t>(fx) & m), y0 = static_cast<int>(static_cast<std::int64_t>(fy) & m);
    const int x1 = (x0 + 1) & m, y1 = (y0 + 1) & m;
    const float ax = x - fx, ay = y - fy;
    const std::uint8_t* L = levels_[static_cast<std::size_t>(level)].data();
    const float t00 = L[index(level, x0, y0)], t10 = L[index(level, x1, y0)];
    const float t01 = L[index(level, x0, y1)], t11 = L[index(level, x1, y1)];
    const float top = t00 + ax * (t10 - t00), bot = t01 + ax * (t11 - t01);
    return kScale * (top + ay * (bot - top));
  }
  /// Row-major. (An 8 x 8 blocked layout was measured 25% slower in the renderer: its index
  /// arithmetic cost more than the cache lines it saved once the texels were 8-bit.)
  std::size_t index(int level, int x, int y) const {
    return static_cast<std::size_t>(y) * static_cast<std::size_t>(size_ >> level) + static_cast<std::size_t>(x);
  }
  static constexpr float kScale = 1.0f / 255.0f;
  int size_;
  /// 8-bit texels (the images are 8-bit too): the bank of 8 textures takes 11 MB instead of 45.
  std::vector<std::vector<std::uint8_t>> levels_;
};

/// The textures the scene's surface patches draw from, one per kind.
class TextureBank {
 public:
  TextureBank(std::uint64_t seed, int size);
  const MipTexture& get(TextureKind k) const { return *textures_[static_cast<std::size_t>(k)]; }
  int size() const { return size_; }

 private:
  int size_;
  std::array<std::unique_ptr<MipTexture>, kTextureKinds> textures_;
};

/// Level-0 texels of one kind (exposed for tests).
std::vector<float> generate_texture(TextureKind kind, int size, std::uint64_t seed);

}  // namespace sulvio::sim

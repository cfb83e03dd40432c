// The simulator's world: a room (floor, walls, ceiling) sized to enclose a trajectory, with boxes
// and pillars inside, all axis-aligned so that a ray meets them by slab tests. Every face is tiled
// into square patches; each patch draws a texture kind, a texel size, a contrast and a brightness
// from the seed, so that texture quality varies across walls and therefore across images.
// Markers are analytic Gaussian dots, exactly locatable in an image (the rendering check of tests).
//
// The description is plain data (written to and read from mav0/sim/scene.yaml), so that the truth of
// a simulated folder can be rebuilt from the folder alone.
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include "sim/texture.hpp"
#include "sulvio/core/so3.hpp"

namespace sulvio::sim {

struct Box {
  Vec3 lo = Vec3::Zero(), hi = Vec3::Zero();  ///< corners, world frame, m
  double albedo = 1.0;                         ///< multiplies every patch of the box
};

/// A Gaussian dot of intensity `amplitude` (added to the surface radiance) and standard deviation
/// sigma_m (m), centred on a face: it must lie on the face's plane.
struct Marker {
  Vec3 center_w = Vec3::Zero();
  double sigma_m = 0.01;
  double amplitude = 0.5;
};

/// Real rooms are mostly large plain surfaces (painted walls, mats, carpet) with some textured
/// objects, and light sources or windows that saturate. With region_m > 0 every face is cut into
/// regions of that side; each region is a light (room walls and ceiling only, with probability
/// light_share), else plain (probability plain_share: one material, a faint texture continuous across
/// its patches), else textured (every patch drawn on its own).
struct SceneMaterials {
  double region_m = 0.0;         ///< 0: off, every patch on its own (the presets easy to hard)
  double plain_share = 0.0;      ///< probability that a region that is not a light is plain
  double light_share = 0.0;      ///< probability that a room wall or ceiling region is a light
  double light_radiance_min = 1.5, light_radiance_max = 3.0;  ///< white = 1
  double plain_contrast_max = 0.35;  ///< a plain region's contrast is drawn in [0.2, 1] x this
  /// Markings on the plain surfaces (tape, posters, labels, a calibration board): with probability
  /// marking_share a plain region's patch carries one, a rectangle of a corner-rich texture at a high
  /// contrast on the region's material. Where a real room's strong corners are: few and sparse.
  double marking_share = 0.0;
  double marking_min_m = 0.05, marking_max_m = 0.6;  ///< its sides, each drawn log-uniformly in this range
  double marking_contrast_min = 0.7, marking_contrast_max = 1.0;  ///< its contrast in this range x the scene's contrast_scale
  /// On the room's floor, the share of the markings that are tape (TextureKind::kTape) in place of the
  /// rectangle: a strip 6-12 cm wide and 0.5-1 m long (within its 1 m patch) along u or v, black with
  /// white dashes. The real V1_01 floor's strong corners are on such strips. 0: none.
  double marking_tape_share = 0.0;
  bool markings() const { return region_m > 0.0 && marking_share > 0.0; }
};

/// The vehicle's own body where the cameras see it (in EuRoC a part of the MAV, 5-20 cm from the
/// lenses, covers the bottom of cam1's image and a corner of cam0's): a flat elliptical disc
/// fixed to the body (IMU) frame, always in front of the scene (it is part of the vehicle), of uniform
/// radiance with a brighter rim. Its frame is the body frame of the written calibration (sensor.yaml):
/// each camera sees it where the real camera sees the real body, whatever the extrinsic error between
/// the written rig and the rendering one (the intrinsic errors move it by well under a pixel). Off
/// while radiance is 0.
struct VehicleBody {
  Vec3 center_b = Vec3::Zero();  ///< disc centre, body frame, m
  Vec3 semi_u_b = Vec3::Zero();  ///< the disc's two semi-axes, orthogonal vectors in the body frame, m
  Vec3 semi_v_b = Vec3::Zero();
  double radiance = 0.0;         ///< white = 1; 0: no body in view
  double rim_radiance = 0.0;     ///< the outer rim, from normalized radius rim_from to 1
  double rim_from = 0.9;
  bool enabled() const { return radiance > 0.0; }
  struct Hit {
    double t = 0.0;         ///< along the ray
    double radiance = 0.0;
  };
  /// Where the ray o_b + t d_b (body frame, t > 0) meets the disc.
  std::optional<Hit> intersect(const Vec3& o_b, const Vec3& d_b) const;
};

struct SceneDescription {
  std::uint64_t seed = 1;       ///< patches and textures derive from it
  Box room;                     ///< seen from the inside
  std::vector<Box> boxes;       ///< solid, seen from the outside
  std::vector<Marker> markers;
  double patch_m = 1.0;         ///< side of a texture patch on a face, m
  double texel_min_m = 0.0015;  ///< range of texel sizes drawn per patch, m
  double texel_max_m = 0.006;
  double contrast_scale = 1.0;  ///< multiplies every patch's contrast (0: untextured, for tests)
  int texture_size = 1024;
  SceneMaterials materials;
};

/// Options for generating a scene around a trajectory.
struct SceneGenerationOptions {
  double margin_min_m = 1.5;     ///< room walls are at least this far beyond the path's bounding box
  double margin_max_m = 4.0;
  double min_extent_m = 12.0;    ///< the room is at least this long and wide (depths beyond 10 m)
  double min_height_m = 3.5;
  double floor_m2_per_box = 6.0;     ///< box count from the floor area
  double floor_m2_per_pillar = 25.0;
  double wall_m_per_box = 6.0;       ///< boxes fixed to the walls at random heights, from the perimeter
  double clearance_m = 0.4;      ///< minimum distance from any box to the path (cameras get ~0.5 m close)
};

/// A room and objects around the sampled path positions (m, world frame), deterministic by seed.
SceneDescription generate_scene(const std::vector<Vec3>& path_w, std::uint64_t seed, const SceneGenerationOptions& options = {});

/// Appearance of a surface.
struct Surface {
  TextureKind kind = TextureKind::kFlat;
  double texel_m = 0.003;
  double contrast = 1.0;   ///< multiplies (texture - 0.5)
  double mean = 0.5;       ///< radiance offset, [0, 1]
  double offset_u = 0.0, offset_v = 0.0;  ///< texel offsets, so that patches of one kind differ
};

/// Appearance of one texture patch, and of the marking it may carry (SceneMaterials).
struct Patch : Surface {
  bool marked = false;
  double mark_u0 = 0.0, mark_v0 = 0.0, mark_u1 = 0.0, mark_v1 = 0.0;  ///< the marking, face coordinates (m)
  Surface mark;
  /// The surface at face coordinates (u, v) of this patch.
  const Surface& at(double u, double v) const { return marked && u >= mark_u0 && u < mark_u1 && v >= mark_v0 && v < mark_v1 ? mark : *this; }
};

struct Hit {
  double t = 0.0;          ///< ray parameter (range for a unit direction), m
  Vec3 p_w = Vec3::Zero();
  int face = -1;           ///< 6 * object + 2 * axis + (normal along +axis); object 0 is the room
};

class Scene {
 public:
  /// Throws std::invalid_argument for an inconsistent description (sizes, a marker off every face).
  explicit Scene(SceneDescription description);
  const SceneDescription& description() const { return d_; }

  /// Number of objects (the room is object 0, then the boxes).
  int objects() const { return static_cast<int>(d_.boxes.size()) + 1; }
  /// Spheres that together bound object k >= 1, for culling: a box is cut into near-cubic chunks
  /// along its long axes, so that a pillar is not one sphere as tall as the room.
  struct Sphere {
    Vec3 center;
    double radius;
    int object;
  };
  const std::vector<Sphere>& culling_spheres() const { return spheres_; }

  /// First surface along the ray o + t d (t > 0), over every object.
  std::optional<Hit> intersect(const Vec3& o_w, const Vec3& d_w) const;
  /// The same over the room and the listed boxes (object indices >= 1) only.
  std::optional<Hit> intersect(const Vec3& o_w, const Vec3& d_w, const int* objects, int count) const;

  /// Unit outward normal (towards the viewer) of a face.
  Vec3 normal(int face) const;
  /// Texture coordinates (m) of a point on a face: the two world axes in the face's plane.
  void face_coordinates(int face, const Vec3& p_w, double* u, double* v) const;
  /// The patch under face coordinates (u, v).
  Patch patch(int face, double u, double v) const;
  Patch patch_cell(int face, std::int64_t i, std::int64_t j) const;
  /// Shade factor of a face (object albedo times a fixed directional light).
  double face_shade(int face) const { return shade_[static_cast<std::size_t>(face)]; }

  /// Remembers the last patch looked up (neighbouring pixels nearly always share it).
  struct PatchCache {
    int face = -1;
    std::int64_t i = 0, j = 0;
    Patch patch;
  };
  /// Radiance in [0, ~1] at a point of a face seen along the unit ray d_w, filtered for the pixel
  /// that sees it: the pixel covers pixel_m across the ray (range x pixel angle) and pixel_m / cos
  /// (incidence) along the face's slope. Textures take the level of detail of the geometric mean,
  /// or, with anisotropic_samples >= 2, up to that many samples along the slope (floor(1/cos) of
  /// them, each at the footprint's length over their number); markers are convolved with that
  /// anisotropic footprint as a Gaussian (std 1/sqrt(12) of each extent, as a box pixel's), analytic
  /// anti-aliasing that keeps their centroid.
  double radiance(const TextureBank& bank, int face, const Vec3& p_w, const Vec3& d_w, double pixel_m, PatchCache* cache = nullptr,
                  int anisotropic_samples = 1) const;

 private:
  SceneDescription d_;
  std::vector<Sphere> spheres_;
  std::vector<double> shade_;
  std::vector<std::vector<int>> face_markers_;
};

}  // namespace sulvio::sim

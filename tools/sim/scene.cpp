#include "sim/scene.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "sim/random.hpp"
#include "sulvio/core/assert.hpp"

namespace sulvio::sim {
namespace {

constexpr double kEps = 1e-9;

/// Distance from a point to an axis-aligned box (0 inside).
double box_distance(const Box& b, const Vec3& p) {
  const Vec3 d = (b.lo - p).cwiseMax(p - b.hi).cwiseMax(Vec3::Zero());
  return d.norm();
}

/// log2 to about 0.01 (enough for a level of detail): exponent plus a quadratic in the mantissa.
double fast_log2(double x) {
  const auto bits = std::bit_cast<std::uint64_t>(x);  // x > 0, normal
  const int e = static_cast<int>((bits >> 52) & 0x7ff) - 1023;
  const double t = std::bit_cast<double>((bits & 0x000fffffffffffffULL) | 0x3ff0000000000000ULL) - 1.0;  // mantissa - 1, [0, 1)
  return e + t * (1.3465 - 0.3465 * t);
}

bool overlaps(const Box& a, const Box& b, double gap) {
  for (int k = 0; k < 3; ++k)
    if (a.hi[k] + gap <= b.lo[k] || b.hi[k] + gap <= a.lo[k]) return false;
  return true;
}

}  // namespace

SceneDescription generate_scene(const std::vector<Vec3>& path, std::uint64_t seed, const SceneGenerationOptions& o) {
  SULVIO_ASSERT(!path.empty(), "a scene needs a path to enclose");
  SULVIO_ASSERT(o.margin_min_m >= 1.0 && o.margin_max_m >= o.margin_min_m, "the room must be at least 1 m beyond the path");
  Rng rng(hash_combine(seed, 0x5ce9e));
  SceneDescription d;
  d.seed = seed;
  Vec3 lo = path.front(), hi = path.front();
  for (const Vec3& p : path) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  for (int k = 0; k < 2; ++k) {
    d.room.lo[k] = lo[k] - rng.uniform(o.margin_min_m, o.margin_max_m);
    d.room.hi[k] = hi[k] + rng.uniform(o.margin_min_m, o.margin_max_m);
  }
  d.room.lo.z() = lo.z() - rng.uniform(o.margin_min_m * 0.8 + 0.2, o.margin_min_m);  // >= 1 m below
  d.room.hi.z() = hi.z() + rng.uniform(o.margin_min_m * 0.8 + 0.2, o.margin_max_m * 0.8);
  // Grow a small room symmetrically to the minimum size (a short path still sees far walls).
  for (int k = 0; k < 3; ++k) {
    const double want = k < 2 ? o.min_extent_m : o.min_height_m;
    const double grow = want - (d.room.hi[k] - d.room.lo[k]);
    if (grow <= 0.0) continue;
    const double below = k < 2 ? 0.5 * grow : 0.3 * grow;
    d.room.lo[k] -= below;
    d.room.hi[k] += grow - below;
  }
  const Box& room = d.room;
  const Vec3 extent = room.hi - room.lo;
  const double area = extent.x() * extent.y(), perimeter = 2.0 * (extent.x() + extent.y());

  // Subsample the path for the clearance test.
  std::vector<Vec3> samples;
  for (std::size_t i = 0; i < path.size(); i += std::max<std::size_t>(1, path.size() / 2000)) samples.push_back(path[i]);
  auto clear = [&](const Box& b) {
    for (const Vec3& p : samples)
      if (box_distance(b, p) < o.clearance_m) return false;
    for (const Box& other : d.boxes)
      if (overlaps(b, other, 0.05)) return false;
    return true;
  };
  auto place = [&](int count, auto make) {
    for (int placed = 0, attempt = 0; placed < count && attempt < 4000; ++attempt) {
      Box b = make();
      b.albedo = rng.uniform(0.6, 1.0);
      if (!clear(b)) continue;
      d.boxes.push_back(b);
      ++placed;
    }
  };
  // Boxes on the floor.
  place(static_cast<int>(std::lround(area / o.floor_m2_per_box)), [&] {
    // One draw per statement: the order of evaluation of arguments is unspecified.
    Vec3 size;
    for (int k = 0; k < 3; ++k) size[k] = rng.uniform(0.3, k < 2 ? 1.4 : std::min(2.0, 0.8 * extent.z()));
    Box b;
    b.lo.z() = room.lo.z();
    for (int k = 0; k < 2; ++k) b.lo[k] = rng.uniform(room.lo[k], room.hi[k] - size[k]);
    b.hi = b.lo + size;
    return b;
  });
  // Pillars, floor to ceiling.
  place(static_cast<int>(std::lround(area / o.floor_m2_per_pillar)), [&] {
    const double s = rng.uniform(0.25, 0.45);
    Box b;
    b.lo.z() = room.lo.z();
    for (int k = 0; k < 2; ++k) b.lo[k] = rng.uniform(room.lo[k] + 0.3, room.hi[k] - 0.3 - s);
    b.hi = Vec3(b.lo.x() + s, b.lo.y() + s, room.hi.z());
    return b;
  });
  // Boxes against a wall, at any height (shelves, cabinets).
  place(static_cast<int>(std::lround(perimeter / o.wall_m_per_box)), [&] {
    const int wall = rng.integer(0, 3);
    Vec3 size;
    for (int k = 0; k < 3; ++k) size[k] = k < 2 ? rng.uniform(0.3, 1.5) : rng.uniform(0.2, 0.8);
    Box b;
    for (int k = 0; k < 3; ++k) b.lo[k] = rng.uniform(room.lo[k], room.hi[k] - size[k]);
    if (wall == 0) b.lo.x() = room.lo.x();
    if (wall == 1) b.lo.x() = room.hi.x() - size.x();
    if (wall == 2) b.lo.y() = room.lo.y();
    if (wall == 3) b.lo.y() = room.hi.y() - size.y();
    b.hi = b.lo + size;
    return b;
  });
  return d;
}

Scene::Scene(SceneDescription description) : d_(std::move(description)) {
  // A description may come from a file (mav0/sim/scene.yaml): bad values throw, the caller names the file.
  if (!((d_.room.hi - d_.room.lo).minCoeff() > 0.0)) throw std::invalid_argument("the room must have a positive size");
  if (!(d_.patch_m > 0.0 && d_.texel_min_m > 0.0 && d_.texel_max_m >= d_.texel_min_m)) throw std::invalid_argument("bad patch or texel size");
  if (d_.texture_size < 64 || (d_.texture_size & (d_.texture_size - 1)) != 0 || d_.texture_size > 8192)
    throw std::invalid_argument("texture_size must be a power of two in 64..8192");
  if (!(d_.contrast_scale >= 0.0)) throw std::invalid_argument("contrast_scale must be >= 0");
  const SceneMaterials& mt = d_.materials;
  if (!(mt.region_m >= 0.0 && mt.region_m <= 1e3 && mt.plain_share >= 0.0 && mt.plain_share <= 1.0 && mt.light_share >= 0.0 && mt.light_share <= 1.0 &&
        mt.light_radiance_min > 0.0 && mt.light_radiance_max >= mt.light_radiance_min && mt.light_radiance_max <= 100.0 &&
        mt.plain_contrast_max >= 0.0 && mt.plain_contrast_max <= 1.0))
    throw std::invalid_argument("scene materials out of range (shares in [0, 1], radiances positive)");
  if (!(mt.marking_share >= 0.0 && mt.marking_share <= 1.0 && mt.marking_min_m > 0.0 && mt.marking_max_m >= mt.marking_min_m &&
        mt.marking_max_m <= 1e3 && mt.marking_contrast_min >= 0.0 && mt.marking_contrast_max >= mt.marking_contrast_min && mt.marking_contrast_max <= 4.0 &&
        mt.marking_tape_share >= 0.0 && mt.marking_tape_share <= 1.0))
    throw std::invalid_argument(
        "scene markings out of range (share and tape share in [0, 1], sides 0 < min <= max <= 1000 m, contrasts 0 <= min <= max <= 4)");
  for (std::size_t k = 0; k < d_.boxes.size(); ++k) {
    const Box& b = d_.boxes[k];
    if (!((b.hi - b.lo).minCoeff() > 0.0)) throw std::invalid_argument("every box must have a positive size");
    const Vec3 size = b.hi - b.lo;
    const double side = std::max(size.minCoeff(), 0.2);
    int n[3];
    for (int a = 0; a < 3; ++a) n[a] = std::max(1, static_cast<int>(std::ceil(size[a] / (1.5 * side))));
    const Vec3 step(size.x() / n[0], size.y() / n[1], size.z() / n[2]);
    for (int i = 0; i < n[0]; ++i)
      for (int j = 0; j < n[1]; ++j)
        for (int l = 0; l < n[2]; ++l)
          spheres_.push_back({b.lo + Vec3((i + 0.5) * step.x(), (j + 0.5) * step.y(), (l + 0.5) * step.z()), 0.5 * step.norm(),
                              static_cast<int>(k) + 1});
  }
  const Vec3 light = Vec3(0.3, 0.5, 1.0).normalized();
  const int faces = 6 * objects();
  shade_.resize(static_cast<std::size_t>(faces));
  face_markers_.resize(static_cast<std::size_t>(faces));
  for (int f = 0; f < faces; ++f) {
    const int object = f / 6;
    const double albedo = object == 0 ? d_.room.albedo : d_.boxes[static_cast<std::size_t>(object - 1)].albedo;
    shade_[static_cast<std::size_t>(f)] = albedo * (0.65 + 0.35 * std::max(0.0, normal(f).dot(light)));
  }
  for (std::size_t m = 0; m < d_.markers.size(); ++m) {
    const Vec3& c = d_.markers[m].center_w;
    bool placed = false;
    for (int f = 0; f < faces && !placed; ++f) {
      const int object = f / 6, axis = (f % 6) / 2;
      const Box& b = object == 0 ? d_.room : d_.boxes[static_cast<std::size_t>(object - 1)];
      const bool plus = f % 2 == 1;
      // Room faces with the normal along +axis lie at lo; box faces with the normal along +axis at hi.
      const double plane = object == 0 ? (plus ? b.lo[axis] : b.hi[axis]) : (plus ? b.hi[axis] : b.lo[axis]);
      if (std::abs(c[axis] - plane) > 1e-9) continue;
      bool inside = true;
      for (int k = 0; k < 3; ++k)
        if (k != axis && (c[k] < b.lo[k] || c[k] > b.hi[k])) inside = false;
      if (inside) face_markers_[static_cast<std::size_t>(f)].push_back(static_cast<int>(m)), placed = true;
    }
    if (!placed) throw std::invalid_argument("marker " + std::to_string(m) + " does not lie on a face of the scene");
  }
}

std::optional<Hit> Scene::intersect(const Vec3& o, const Vec3& d) const {
  std::vector<int> all(d_.boxes.size());
  for (std::size_t k = 0; k < all.size(); ++k) all[k] = static_cast<int>(k) + 1;
  return intersect(o, d, all.data(), static_cast<int>(all.size()));
}

std::optional<Hit> Scene::intersect(const Vec3& o, const Vec3& d, const int* objects, int count) const {
  const Vec3 inv(1.0 / d.x(), 1.0 / d.y(), 1.0 / d.z());  // +-inf for a zero component: slab tests stay right
  Hit best;
  best.t = std::numeric_limits<double>::infinity();
  // Room, from the inside: the nearest exit plane.
  {
    const Box& r = d_.room;
    for (int a = 0; a < 3; ++a) {
      if (d[a] == 0.0) continue;
      const double t = ((d[a] > 0.0 ? r.hi[a] : r.lo[a]) - o[a]) * inv[a];
      if (t > kEps && t < best.t) {
        best.t = t;
        best.face = 2 * a + (d[a] > 0.0 ? 0 : 1);
      }
    }
  }
  for (int i = 0; i < count; ++i) {
    const int k = objects[i];
    const Box& b = d_.boxes[static_cast<std::size_t>(k - 1)];
    double tnear = -std::numeric_limits<double>::infinity(), tfar = std::numeric_limits<double>::infinity();
    int axis = -1;
    for (int a = 0; a < 3; ++a) {
      double t0 = (b.lo[a] - o[a]) * inv[a], t1 = (b.hi[a] - o[a]) * inv[a];
      if (std::isnan(t0) || std::isnan(t1)) {  // d[a] == 0 and o on a slab plane
        if (o[a] < b.lo[a] || o[a] > b.hi[a]) tfar = -1.0;
        continue;
      }
      if (t0 > t1) std::swap(t0, t1);
      if (t0 > tnear) tnear = t0, axis = a;
      tfar = std::min(tfar, t1);
    }
    if (axis < 0 || tnear > tfar || tnear <= kEps || tnear >= best.t) continue;
    best.t = tnear;
    best.face = 6 * k + 2 * axis + (d[axis] > 0.0 ? 0 : 1);
  }
  if (best.face < 0) return std::nullopt;
  best.p_w = o + best.t * d;
  return best;
}

std::optional<VehicleBody::Hit> VehicleBody::intersect(const Vec3& o_b, const Vec3& d_b) const {
  if (!enabled()) return std::nullopt;
  const Vec3 n = semi_u_b.cross(semi_v_b);
  const double den = n.dot(d_b);
  if (std::abs(den) < 1e-12 * n.norm() * d_b.norm()) return std::nullopt;
  const double t = n.dot(center_b - o_b) / den;
  if (!(t > 0.0)) return std::nullopt;
  const Vec3 p = o_b + t * d_b - center_b;
  const double s = p.dot(semi_u_b) / semi_u_b.squaredNorm(), w = p.dot(semi_v_b) / semi_v_b.squaredNorm();
  const double rho2 = s * s + w * w;
  if (rho2 > 1.0) return std::nullopt;
  return Hit{t, rho2 >= rim_from * rim_from ? rim_radiance : radiance};
}

Vec3 Scene::normal(int face) const {
  Vec3 n = Vec3::Zero();
  n[(face % 6) / 2] = face % 2 == 1 ? 1.0 : -1.0;
  return n;
}

void Scene::face_coordinates(int face, const Vec3& p, double* u, double* v) const {
  const int axis = (face % 6) / 2;
  if (axis == 0) *u = p.y(), *v = p.z();
  else if (axis == 1) *u = p.x(), *v = p.z();
  else *u = p.x(), *v = p.y();
}

Patch Scene::patch(int face, double u, double v) const {
  return patch_cell(face, static_cast<std::int64_t>(std::floor(u / d_.patch_m)), static_cast<std::int64_t>(std::floor(v / d_.patch_m)));
}

Patch Scene::patch_cell(int face, std::int64_t i, std::int64_t j) const {
  auto cell_hash = [&](std::uint64_t seed, std::int64_t a, std::int64_t b) {
    return hash_combine(hash_combine(hash_combine(seed, static_cast<std::uint64_t>(face)), static_cast<std::uint64_t>(a)), static_cast<std::uint64_t>(b));
  };
  const SceneMaterials& m = d_.materials;
  if (m.region_m > 0.0) {
    // The region holding this patch decides first (its own hash stream: the patch draws below are
    // those of a scene without materials).
    const auto per = std::max<std::int64_t>(1, std::llround(m.region_m / d_.patch_m));
    auto floor_div = [](std::int64_t a, std::int64_t b) { return a >= 0 ? a / b : -((-a + b - 1) / b); };
    std::uint64_t g = cell_hash(hash_combine(d_.seed, 0x4e610), floor_div(i, per), floor_div(j, per));
    auto draw = [&g] { g = mix64(g); return to_unit(g); };
    // Two independent draws: whether a region is a light, and otherwise whether it is plain, so
    // that switching the lights off leaves the plain regions where they were.
    const double r_light = draw(), r_plain = draw();
    const bool room_face = face < 6, floor_face = face == 5;  // the room's floor is face 5 (seen looking down)
    Patch p;
    p.offset_u = draw() * d_.texture_size;
    p.offset_v = draw() * d_.texture_size;
    if (room_face && !floor_face && r_light < m.light_share) {
      p.kind = TextureKind::kFlat;
      p.texel_m = d_.texel_max_m;
      p.contrast = 0.02;
      p.mean = m.light_radiance_min + (m.light_radiance_max - m.light_radiance_min) * draw();
      return p;
    }
    if (r_plain < m.plain_share) {
      // Fabric, carpet and paint. Always some fine structure: a surface with none (the smooth kind,
      // once 30% of these) leaves only the sensor noise for a corner detector to find, and such
      // corners drift off at once (3 s of V1_01, seed 3: 11.2 of 200 tracks per frame failed the
      // reference alignment with such surfaces, 7.1 without them; 0.65 on the real frames).
      p.kind = TextureKind::kGrain;
      p.texel_m = d_.texel_min_m * std::pow(d_.texel_max_m / d_.texel_min_m, draw());
      p.contrast = d_.contrast_scale * m.plain_contrast_max * (0.2 + 0.8 * draw());
      p.mean = 0.3 + 0.35 * draw();
      if (m.marking_share > 0.0) {
        // Its own hash stream per patch: the plain material above stays what it was without markings.
        std::uint64_t k = cell_hash(hash_combine(d_.seed, 0x3a4b1), i, j);
        auto mark = [&k] { k = mix64(k); return to_unit(k); };
        if (mark() < m.marking_share) {
          auto side = [&] { return std::min(d_.patch_m, m.marking_min_m * std::pow(m.marking_max_m / m.marking_min_m, mark())); };
          const double su = side();  // one draw per statement: u's side first
          const double sv = side();
          p.marked = true;
          p.mark_u0 = (static_cast<double>(i) * d_.patch_m) + mark() * (d_.patch_m - su);
          p.mark_v0 = (static_cast<double>(j) * d_.patch_m) + mark() * (d_.patch_m - sv);
          p.mark_u1 = p.mark_u0 + su;
          p.mark_v1 = p.mark_v0 + sv;
          // Printed and taped things: rectangles, dots, a checkerboard.
          static constexpr TextureKind kinds[] = {TextureKind::kMondrian, TextureKind::kDots, TextureKind::kChecker};
          p.mark.kind = kinds[std::min(2, static_cast<int>(3.0 * mark()))];
          p.mark.texel_m = d_.texel_min_m * std::pow(d_.texel_max_m / d_.texel_min_m, mark());
          p.mark.contrast = d_.contrast_scale * (m.marking_contrast_min + (m.marking_contrast_max - m.marking_contrast_min) * mark());
          p.mark.mean = 0.3 + 0.4 * mark();
          p.mark.offset_u = mark() * d_.texture_size;
          p.mark.offset_v = mark() * d_.texture_size;
          if (floor_face && m.marking_tape_share > 0.0) {
            // Tape, in place of the rectangle: its own stream, so that the draws above are those of a
            // record without it.
            std::uint64_t q = cell_hash(hash_combine(d_.seed, 0x7a9e5), i, j);
            auto tape = [&q] { q = mix64(q); return to_unit(q); };
            if (tape() < m.marking_tape_share) {
              const bool along_u = tape() < 0.5;
              const double width = 0.06 + 0.06 * tape();
              const double length = std::min(d_.patch_m, 0.5 + 0.5 * tape());
              const double tu = along_u ? length : std::min(d_.patch_m, width), tv = along_u ? std::min(d_.patch_m, width) : length;
              p.mark_u0 = (static_cast<double>(i) * d_.patch_m) + tape() * (d_.patch_m - tu);
              p.mark_v0 = (static_cast<double>(j) * d_.patch_m) + tape() * (d_.patch_m - tv);
              p.mark_u1 = p.mark_u0 + tu;
              p.mark_v1 = p.mark_v0 + tv;
              p.mark.kind = TextureKind::kTape;
              p.mark.texel_m = width / 32.0;  // the dashes' size follows the tape's width (texture.cpp)
              // Not the markings' contrast: black at 0.1, white at 0.85-0.97 (V1_01's cam0 at 274.36 s:
              // the tape 40-50 DN, its dashes up to 190-230, the carpet around it 145-160).
              p.mark.mean = 0.5;
              p.mark.contrast = 1.0;
            }
          }
        }
      }
      return p;
    }
  }
  std::uint64_t h = cell_hash(d_.seed, i, j);
  auto next = [&h] { h = mix64(h); return to_unit(h); };
  // Kind frequencies: corner-rich textures most often, then blobs, patterns, edges and blanks.
  static constexpr double cumulative[kPatchKinds] = {0.20, 0.38, 0.50, 0.60, 0.66, 0.76, 0.89, 1.0};
  const double r = next();
  int kind = 0;
  while (kind < kPatchKinds - 1 && r > cumulative[kind]) ++kind;
  Patch p;
  p.kind = static_cast<TextureKind>(kind);
  // With materials (a real room), no surface is without fine structure (see the plain regions above).
  if (m.region_m > 0.0 && (p.kind == TextureKind::kSmooth || p.kind == TextureKind::kFlat)) p.kind = TextureKind::kGrain;
  p.texel_m = d_.texel_min_m * std::pow(d_.texel_max_m / d_.texel_min_m, next());
  p.contrast = d_.contrast_scale * (next() < 0.15 ? 0.05 + 0.15 * next() : 0.3 + 0.7 * next());
  p.mean = 0.3 + 0.4 * next();
  p.offset_u = next() * d_.texture_size;
  p.offset_v = next() * d_.texture_size;
  return p;
}

double Scene::radiance(const TextureBank& bank, int face, const Vec3& p_w, const Vec3& d_w, double pixel_m, PatchCache* cache,
                       int anisotropic_samples) const {
  const int axis = (face % 6) / 2;
  const double cos_inc = std::max(std::abs(d_w[axis]), 0.05);  // the face normal is an axis
  const double footprint_m = pixel_m / std::sqrt(cos_inc);
  double u = 0.0, v = 0.0;
  face_coordinates(face, p_w, &u, &v);
  const auto i = static_cast<std::int64_t>(std::floor(u / d_.patch_m)), j = static_cast<std::int64_t>(std::floor(v / d_.patch_m));
  PatchCache local;
  PatchCache& pc = cache ? *cache : local;
  if (pc.face != face || pc.i != i || pc.j != j) pc = {face, i, j, patch_cell(face, i, j)};
  const Surface& p = pc.patch.at(u, v);
  double value = p.mean;
  if (p.contrast > 0.0) {
    const double inv_texel = 1.0 / p.texel_m;
    const double lod = fast_log2(std::max(footprint_m, 1e-12) * inv_texel);
    // Reduce to one period of the tile in double, so that the float sampler keeps its precision.
    const double n = d_.texture_size;
    double tu = u * inv_texel + p.offset_u, tv = v * inv_texel + p.offset_v;
    tu -= n * std::floor(tu / n);
    tv -= n * std::floor(tv / n);
    const MipTexture& tex = bank.get(p.kind);
    // Seen obliquely, the footprint is 1/cos longer along the slope (the ray projected onto the
    // face) than across it. Isotropic: one sample at the geometric mean of the two (blurred across,
    // aliased along). Anisotropic: n = floor(1/cos) samples spread along the slope, each at the
    // footprint's length over n (never below its width), up to anisotropic_samples.
    const int ns = std::min(anisotropic_samples, static_cast<int>(1.0 / cos_inc));
    double t = 0.0;
    if (ns < 2) {
      t = tex.sample(tu, tv, lod);
    } else {
      const double step = pixel_m / cos_inc * inv_texel / ns;  // texels
      const double lod_s = fast_log2(std::max(step, 1e-12));
      double su = 0.0, sv = 0.0;
      face_coordinates(face, d_w, &su, &sv);  // the ray's slope on the face, in (u, v) (the map is linear)
      const double sn = std::hypot(su, sv);
      const double eu = sn > 1e-12 ? su / sn : 1.0, ev = sn > 1e-12 ? sv / sn : 0.0;
      for (int k = 0; k < ns; ++k) {
        const double off = (k + 0.5 - 0.5 * ns) * step;
        t += tex.sample(tu + off * eu, tv + off * ev, lod_s);
      }
      t /= ns;
    }
    value = std::clamp(p.mean + p.contrast * (t - 0.5), 0.0, p.mean > 1.0 ? 2.0 * p.mean : 1.0);  // only lights exceed white
  }
  value *= face_shade(face);
  for (int m : face_markers_[static_cast<std::size_t>(face)]) {
    // The dot convolved with the pixel's footprint on the face: along the slope (the ray projected
    // onto the face) the footprint is 1/cos longer. The integral of the dot is kept.
    const Marker& mk = d_.markers[static_cast<std::size_t>(m)];
    Vec3 slope = d_w;
    slope[axis] = 0.0;
    const double sn = slope.norm();
    slope = sn > 1e-12 ? Vec3(slope / sn) : Vec3::Unit((axis + 1) % 3);
    const Vec3 off = p_w - mk.center_w;
    const double a = off.dot(slope), b2 = std::max(0.0, off.squaredNorm() - a * a);
    const double s2 = mk.sigma_m * mk.sigma_m;
    const double va = s2 + pixel_m * pixel_m / (12.0 * cos_inc * cos_inc), vb = s2 + pixel_m * pixel_m / 12.0;
    const double q = a * a / va + b2 / vb;
    if (q < 50.0) value += mk.amplitude * s2 / std::sqrt(va * vb) * std::exp(-0.5 * q);
  }
  return value;
}

}  // namespace sulvio::sim

#include "clutter.hpp"

#include <algorithm>
#include <cmath>

#include "render/billet_surface.hpp"
#include "rng.hpp"

namespace billetmark::render::detail {
namespace {

constexpr double kPi = 3.14159265358979323846;

template <typename F>
void forEachCell(const BilletInstance& b, double a0, double a1, F&& f) {
  const double len = b.geometry.length_m;
  a0 = std::max(a0, 0.0);
  a1 = std::min(a1, len);
  if (!(a1 >= a0)) return;
  const long c0 = static_cast<long>(std::floor(a0 / kClutterCellM));
  const long c1 = static_cast<long>(std::floor(a1 / kClutterCellM));
  for (long c = c0; c <= c1; ++c) {
    for (const sim::BilletFace face : {sim::BilletFace::kB, sim::BilletFace::kA}) f(c, face);
  }
}

}  // namespace

void generateIndications(const BilletInstance& b, double a0, double a1,
                         std::vector<ClutterItem>& out) {
  const MtSurface& mt = b.mt;
  const double L = b.geometry.width_m;
  const double len = b.geometry.length_m;
  forEachCell(b, a0, a1, [&](long cell, sim::BilletFace face) {
    const double cell_len = std::min(kClutterCellM, len - cell * kClutterCellM);
    if (cell_len <= 0.0) return;
    const double area = L * cell_len;
    struct KindSpec {
      IndicationKind kind;
      bool enabled;
      double density;
    };
    const KindSpec kinds[] = {{IndicationKind::kScratch, mt.scratches_enabled, mt.scratch_density_per_m2},
                              {IndicationKind::kClump, mt.clumps_enabled, mt.clump_density_per_m2},
                              {IndicationKind::kSpeck, mt.specks_enabled, mt.speck_density_per_m2}};
    for (const KindSpec& k : kinds) {
      if (!k.enabled || k.density <= 0.0) continue;
      const std::uint64_t stream = (static_cast<std::uint64_t>(k.kind) << 56) ^
                                   (static_cast<std::uint64_t>(face) << 48) ^
                                   static_cast<std::uint64_t>(cell);
      const std::uint64_t key = streamKey(mt.seed, stream);
      KeyedRng rng(key);
      const int n = rng.poisson(k.density * area);
      for (int i = 0; i < n; ++i) {
        ClutterItem it;
        it.kind = k.kind;
        it.face = face;
        const double across = rng.uniform(0.0, L);
        const double along = cell * kClutterCellM + rng.uniform(0.0, cell_len);
        it.centre = Eigen::Vector2d(perimeterOf(b.geometry, face, across), along);
        it.angle_rad = rng.uniform(0.0, kPi);
        switch (k.kind) {
          case IndicationKind::kScratch:
            it.size_m = rng.uniform(mt.scratch_length_min_m, mt.scratch_length_max_m);
            it.radiance = rng.uniform(mt.scratch_radiance_min, mt.scratch_radiance_max);
            break;
          case IndicationKind::kClump:
            it.size_m = rng.uniform(mt.clump_diameter_min_m, mt.clump_diameter_max_m);
            it.radiance = rng.uniform(mt.clump_radiance_min, mt.clump_radiance_max);
            break;
          case IndicationKind::kSpeck:
            it.size_m = rng.uniform(mt.speck_diameter_min_m, mt.speck_diameter_max_m);
            it.radiance = mt.speck_radiance * rng.uniform(0.6, 1.4);
            break;
        }
        it.id = hashAt(key, static_cast<std::uint64_t>(i));
        out.push_back(it);
      }
    }
  });
}

void generateWetPatches(const BilletInstance& b, double a0, double a1, std::vector<WetBlob>& out) {
  const WetPatches& w = b.wet;
  if (w.density_per_m2 <= 0.0) return;
  const double L = b.geometry.width_m;
  const double len = b.geometry.length_m;
  forEachCell(b, a0, a1, [&](long cell, sim::BilletFace face) {
    const double cell_len = std::min(kClutterCellM, len - cell * kClutterCellM);
    if (cell_len <= 0.0) return;
    const std::uint64_t key =
        streamKey(w.seed, (static_cast<std::uint64_t>(face) << 48) ^ static_cast<std::uint64_t>(cell));
    KeyedRng rng(key);
    const int n = rng.poisson(w.density_per_m2 * L * cell_len);
    for (int i = 0; i < n; ++i) {
      WetBlob blob;
      const double across = rng.uniform(0.0, L);
      const double along = cell * kClutterCellM + rng.uniform(0.0, cell_len);
      blob.centre = Eigen::Vector2d(perimeterOf(b.geometry, face, across), along);
      blob.radius_m = rng.uniform(w.radius_min_m, w.radius_max_m);
      blob.id = hashAt(key, static_cast<std::uint64_t>(i));
      out.push_back(blob);
    }
  });
}

}  // namespace billetmark::render::detail

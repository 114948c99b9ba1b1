#pragma once
// False MT indications and wet patches of a billet, drawn per surface cell (face x 100 mm of
// length) from the billet's seeds with a counter-based generator: the same billet always has the
// same clutter, wherever the view is, and each kind has its own streams.

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "render/mt_camera.hpp"
#include "render/scene_state.hpp"

namespace billetmark::render::detail {

constexpr double kClutterCellM = 0.1;

struct ClutterItem {
  IndicationKind kind = IndicationKind::kScratch;
  sim::BilletFace face = sim::BilletFace::kA;
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();  ///< sheet (perimeter, along), m
  double angle_rad = 0.0;   ///< scratch direction in the sheet (0 = along the perimeter)
  double size_m = 0.0;      ///< scratch length, clump or speck diameter
  double radiance = 0.0;
  std::uint64_t id = 0;     ///< unique per billet, stable
};

struct WetBlob {
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();  ///< sheet (perimeter, along), m
  double radius_m = 0.0;
  std::uint64_t id = 0;
};

/// Indications whose cell overlaps along [a0, a1], kinds as enabled in billet.mt.
void generateIndications(const BilletInstance& billet, double a0, double a1,
                         std::vector<ClutterItem>& out);

/// Wet patches whose cell overlaps along [a0, a1].
void generateWetPatches(const BilletInstance& billet, double a0, double a1, std::vector<WetBlob>& out);

}  // namespace billetmark::render::detail

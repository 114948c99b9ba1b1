#pragma once
// The lowest-frequency part of the billet's surface texture, evaluated on the CPU at the billet
// mesh's vertices (SurfaceAppearance::texture_mesh_step_m apart, on a grid fixed to the billet, the
// same in every camera) and interpolated: the ground-patch field, value noise on 80 mm cells of a
// rotated lattice. Everything finer (mill scale, grinding streaks, grain) runs per pixel in
// shaders.cpp's surfaceTexture(). Per-pixel noise costs llvmpipe about 1 ns a pixel an octave, a
// triangle about 0.6 us: this split keeps both small.

#include <Eigen/Core>
#include <cstdint>

#include "render/scene_state.hpp"

namespace billetmark::render::detail {

/// Value noise in [0, 1] on the integer lattice (smoothstep interpolation), hashed with `seed`.
double valueNoise(double x, double y, std::uint32_t seed);

/// Cell size of the ground-patch field, m.
constexpr double kGroundCellM = 0.08;

/// The ground-patch field at sheet coordinates `s` (perimeter, along), [0, 1]: ground where it is
/// above the coverage threshold.
float groundField(std::uint32_t seed, const Eigen::Vector2d& s);

/// The grain's contrast as a pixel of footprint `w` (in grain cells) records it, relative to a
/// point sample: the standard deviation of the shader's value noise averaged over a w x w box is
/// 1 / sqrt(1 + 0.55 w^2) of the noise's own (0.93 at w = 0.5, 0.80 at 1, 0.56 at 2; numerical
/// integration, within 0.01). A coarse pixel keeps most of the grain a fine one sees. The shader
/// samples the grain once per pixel, so beyond two cells a pixel it fades to nothing at three
/// instead of aliasing.
double grainContrastFactor(double w);

/// Floor blotches at world (x, y), in [0.6, 1.4] (170 mm cells).
float floorField(const Eigen::Vector2d& xy);

}  // namespace billetmark::render::detail

#pragma once
// Scenes shared by the render tests, benchmark and sample writer.

#include <cmath>

#include "render/depth_camera.hpp"
#include "render/mt_camera.hpp"
#include "render/scene_state.hpp"

namespace billetmark::render::testing {

/// The default line with one 14 m billet whose head is at Y = head_y_m (default: it spans both
/// stations), flaws on both faces near both stations, and a chalk line beside a flaw. The roller
/// table is shifted so a roller sits 0.15 m downstream of each station (in the 3D camera's view).
inline LineLayout sampleLine() {
  LineLayout line;
  line.first_roller_y_m = -13.85;
  return line;
}

inline SceneState lineScene(double head_y_m = 10.3) {
  const LineLayout line = sampleLine();
  SceneState s = emptyLineScene(line);
  BilletInstance b;
  b.geometry.length_m = 14.0;
  b.geometry.texture_seed = 7;
  b.T_world_billet = nominalBilletPose(line, head_y_m);
  b.mt.seed = 11;
  b.wet.seed = 13;
  // Billet position (along) at world Y: along = head_y - Y.
  const double at_mt = head_y_m - line.mt_station_y_m;
  const double at_3d = head_y_m - line.depth_station_y_m;
  auto flaw = [&](int id, sim::BilletFace face, double across, double start, double len, double width,
                  double contrast, double period = 0.0, double duty = 1.0) {
    sim::FlawLine f;
    f.id = id;
    f.face = face;
    f.across_m = across;
    f.start_m = start;
    f.length_m = len;
    f.width_m = width;
    f.contrast = contrast;
    f.dash_period_m = period;
    f.dash_duty = duty;
    b.flaws.push_back(f);
  };
  flaw(1, sim::BilletFace::kA, 0.055, at_mt - 0.08, 0.30, 0.0010, 1.0);
  flaw(2, sim::BilletFace::kA, 0.100, at_mt - 0.02, 0.05, 0.0006, 0.6, 0.012, 0.6);
  flaw(3, sim::BilletFace::kB, 0.081, at_mt - 0.10, 0.40, 0.0015, 0.8);
  flaw(4, sim::BilletFace::kA, 0.071, at_3d - 0.15, 0.25, 0.0012, 1.0);
  flaw(5, sim::BilletFace::kB, 0.046, at_3d - 0.05, 0.20, 0.0008, 1.0);
  // Chalk along flaw 4 (as the manipulator would draw it), and a calibration dot.
  sim::ChalkStroke c;
  c.flaw_id = 4;
  for (int i = 0; i <= 40; ++i) {
    const double a = at_3d - 0.15 + 0.25 * i / 40.0;
    c.points.push_back(sim::facePointStraight(b.geometry, sim::BilletFace::kA, 0.071 + 0.0015, a));
  }
  b.chalk.push_back(c);
  sim::ChalkStroke dot;
  dot.points.push_back(sim::facePointStraight(b.geometry, sim::BilletFace::kB, 0.10, at_3d + 0.1));
  b.chalk.push_back(dot);
  s.billets.push_back(b);
  return s;
}

}  // namespace billetmark::render::testing

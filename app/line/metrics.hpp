#pragma once
// The accuracy metrics of shared/DESIGN.md ("Metrics"): the chalk's centre line against the
// flaw's, along the flaw, on the billet's own surface coordinates.
//
// - The true flaw line: face f, across-face coordinate s (mm), from y_start to y_start + length
//   on the billet.
// - The chalk trace: the chalk tip's contact points on the billet, recorded while down and
//   touching, as (face, across, along) on the billet.
// - d(y) = s_chalk(y) - s_flaw(y); per flaw: mean |d| (Fig. 9), max |d|, start and end offsets.
// - Covered fraction: share of the flaw's length where chalk is present and
//   |d| + flaw_width / 2 <= chalk_width / 2. Fully covered: covered fraction >= 0.99.

#include <vector>

#include "sim/scene.hpp"

namespace billetmark::line {

/// A chalk contact point in the billet's surface coordinates.
struct ChalkSample {
  sim::BilletFace face = sim::BilletFace::kA;
  double across_m = 0.0;
  double along_m = 0.0;
};

struct MetricsConfig {
  double sample_step_m = 0.001;   ///< d(y) is evaluated every this along the flaw
  double fully_covered_fraction = 0.99;
};

struct FlawDeviation {
  int samples = 0;               ///< points along the flaw evaluated
  int samples_with_chalk = 0;
  double mean_abs_dev_m = 0.0;   ///< over the samples with chalk (NaN when none)
  double mean_dev_m = 0.0;       ///< signed: chalk minus flaw across the face (sim's across_m
                                 ///< direction), over the samples with chalk (NaN when none)
  double max_abs_dev_m = 0.0;
  double covered_fraction = 0.0;
  bool fully_covered = false;
  double start_offset_m = 0.0;   ///< chalk start minus flaw start along the billet (NaN: none)
  double end_offset_m = 0.0;     ///< chalk end minus flaw end (NaN: none)
};

/// Deviation of the chalk (on the flaw's face) from `flaw`, chalk of width chalk_width_m.
FlawDeviation measureDeviation(const sim::FlawLine& flaw, const std::vector<ChalkSample>& chalk,
                               double chalk_width_m, const MetricsConfig& config = {});

}  // namespace billetmark::line

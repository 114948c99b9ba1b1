// One default trial (scenarios/nominal.yaml: a 14 m billet with 4 random flaws, mode fused) from
// the first roller to the last billet's tail past the chalk: the twin's physics, both MT cameras'
// frames, 2D detection, the 3D frames and their relocalization, the manipulator and the chalk.
// Target (issue 5): <= 10 s wall, one trial at a time. The calibration in the twin runs once
// before the timing, as `run` and `sweep` do. cpu_s_all_threads is the process CPU time per
// trial over every thread (llvmpipe's included): on a 2-core machine that others share, wall time
// swings with their load, this much less. sweep_200_min is the 200-trial sweep this rate implies
// on both cores (two trials at a time, each paying its CPU on one core).
#include <benchmark/benchmark.h>

#include <cstdio>
#include <ctime>
#include <string>

#include "trial.hpp"
#include "scenarios/scenario.hpp"

namespace {

using namespace billetmark;

double processCpuS() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + ts.tv_nsec * 1e-9;
}

void BM_DefaultTrial(benchmark::State& state) {
  const scenarios::Scenario sc = scenarios::loadScenario(std::string(BILLETMARK_SOURCE_DIR) + "/scenarios/nominal.yaml");
  const app::TrialSpec spec = app::scenarioTrialSpec(sc);
  const app::CalibrationOutcome cal = app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, sc.seed,
                                                           sc.calibration_points, sc.picking_error_mm * 1e-3);
  if (!cal.error.empty()) {
    state.SkipWithError(cal.error.c_str());
    return;
  }
  std::uint64_t seed = sc.seed;
  double render_s = 0.0, rss = 0.0;
  int flaws = 0;
  const double cpu0 = processCpuS();
  for (auto _ : state) {
    const app::TrialResult r = app::runTrial(spec, cal, seed++);
    if (!r.error.empty()) {
      state.SkipWithError(r.error.c_str());
      return;
    }
    render_s += r.render_s;
    rss = std::max(rss, r.peak_rss_mb);
    flaws += static_cast<int>(r.flaws.size());
  }
  const double n = static_cast<double>(state.iterations());
  const double cpu = (processCpuS() - cpu0) / n;
  state.counters["cpu_s_all_threads"] = cpu;
  state.counters["render_s"] = render_s / n;
  state.counters["peak_rss_mb"] = rss;
  state.counters["flaws"] = flaws / n;
  state.counters["sweep_200_min"] = 200.0 * cpu / 2.0 / 60.0;
}

BENCHMARK(BM_DefaultTrial)->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1)->Repetitions(3);

}  // namespace

BENCHMARK_MAIN();

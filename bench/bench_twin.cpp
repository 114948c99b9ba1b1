// The twin's physics: Bullet step time on the roller table with a 14 m billet (target <= 10 us a
// step), and a 14 m billet's whole pass from detection (head at Y = 0) until its tail is past
// the chalk (target <= 1.5 s), both with perturbations off and on. Prints parseable figures.
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <string>
#include <thread>

#include "bench_support.hpp"
#include "sim/twin.hpp"

namespace {

using namespace billetmark;

/// Perturbations of the order a real line has (the scenarios choose their own).
sim::TwinConfig perturbedConfig() {
  sim::TwinConfig c;
  c.perturbations.roller_height_sigma_m = 0.0005;
  c.perturbations.roller_lateral_sigma_m = 0.0005;
  c.perturbations.roller_eccentricity_sigma_m = 0.0002;
  c.perturbations.groove_asymmetry_sigma_rad = 0.3 * 3.14159265358979323846 / 180.0;
  c.perturbations.push_force_sigma_n = Eigen::Vector3d(300.0, 100.0, 300.0);
  c.perturbations.push_torque_sigma_nm = Eigen::Vector3d(20.0, 50.0, 20.0);
  return c;
}

sim::TwinConfig configFor(bool perturbed) { return perturbed ? perturbedConfig() : sim::TwinConfig{}; }

/// One physics step with a 14 m billet on the table (7 rollers under it), mid-line.
void BM_Step(benchmark::State& state) {
  const bool perturbed = state.range(0) != 0;
  sim::Twin twin(configFor(perturbed), 7);
  sim::BilletGeometry g;
  g.length_m = 14.0;
  twin.addBillet(g, {}, 6.0);
  twin.stepFor(0.2);  // seated and running
  for (auto _ : state) twin.step();
  state.SetLabel(perturbed ? "perturbed" : "quiet");
  state.counters["us_per_step"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
}

/// The whole pass: head at the detection station until the tail is 0.2 m past the chalk.
void BM_Pass(benchmark::State& state) {
  const bool perturbed = state.range(0) != 0;
  sim::TwinConfig c = configFor(perturbed);
  sim::BilletGeometry g;
  g.length_m = 14.0;
  c.travel_m = g.length_m + c.line.chalk_y_m - c.line.detection_y_m + 0.2;
  double steps = 0.0;
  for (auto _ : state) {
    sim::Twin twin(c, 7);
    twin.addBillet(g, {}, c.line.detection_y_m);
    const sim::TwinRunResult r = twin.run();
    if (!r.completed) {
      state.SkipWithError(r.message.c_str());
      return;
    }
    steps = static_cast<double>(r.steps);
  }
  state.SetLabel(perturbed ? "perturbed" : "quiet");
  state.counters["steps"] = steps;
}

BENCHMARK(BM_Step)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond)->Repetitions(5)->ReportAggregatesOnly(true);
BENCHMARK(BM_Pass)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->Iterations(1)->Repetitions(3)->ReportAggregatesOnly(true);

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  bench::MedianReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  const sim::TwinConfig c;
  std::printf("\nmachine: %s, %u hardware threads\n", bench::cpuModel().c_str(), std::thread::hardware_concurrency());
  std::printf("physics: time_step_s=%g solver_iterations=%d, 14 m billet, %zu rollers\n", c.physics.time_step_s,
              c.physics.solver_iterations, c.line.rollerYs().size());
  std::printf("median step_us quiet=%.2f perturbed=%.2f (target <= 10)\n", reporter.median_ms["BM_Step/0"],
              reporter.median_ms["BM_Step/1"]);
  std::printf("median pass_s quiet=%.3f perturbed=%.3f (target <= 1.5)\n", reporter.median_ms["BM_Pass/0"] / 1000.0,
              reporter.median_ms["BM_Pass/1"] / 1000.0);
  std::printf("peak_rss_mb=%.1f\n", bench::peakRssMb());
  return 0;
}

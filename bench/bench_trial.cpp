// One default trial (scenarios/nominal.yaml: a 14 m billet with 4 random flaws, mode fused) from
// the first roller to the last billet's tail past the chalk: the twin's physics, both MT cameras'
// frames, 2D detection, the 3D frames and their relocalization, the manipulator and the chalk.
// Target (issue 5): <= 10 s wall, one trial at a time. The calibration in the twin runs once
// before the timing, as `run` and `sweep` do. cpu_s_all_threads is the process CPU time per
// trial over every thread (llvmpipe's included): on a 2-core machine that others share, wall time
// swings with their load, this much less. sweep_200_min_cpu_bound is the 200-trial sweep this
// CPU time implies on both cores if two trials at a time each paid it on one core: a lower bound.
//
// The pace of a sweep, two trials at a time on the 2 cores, the same 4 trials both ways:
//  - BM_TwoTrialsInWorkerProcesses, as `billetmark sweep` runs them: two worker processes
//    (app/process_pool.hpp), each rasterizing in its trial's thread. The timing includes
//    starting them and their shader compiles (a sweep pays that once per worker). It runs first:
//    this process must not have rendered yet when it forks.
//  - BM_TwoTrialsAtOnce, as `run` and `fig9` run them: two worker threads of this process, each
//    with its renderer compiled before the timing, sharing llvmpipe's one rasterizer queue.
// sweep_200_min is 200 trials at that pace; the ratio of the two is what processes gain.
#include <benchmark/benchmark.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <thread>
#include <vector>
#include <string>

#include "calibration_codec.hpp"
#include "process_pool.hpp"
#include "scenarios/scenario.hpp"
#include "trial.hpp"

namespace {

using namespace billetmark;

double processCpuS() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + ts.tv_nsec * 1e-9;
}

void BM_TwoTrialsInWorkerProcesses(benchmark::State& state) {
  if (!app::singleThreaded()) {
    state.SkipWithError("this process already renders: run this benchmark first (or alone)");
    return;
  }
  const scenarios::Scenario sc = scenarios::loadScenario(std::string(BILLETMARK_SOURCE_DIR) + "/scenarios/nominal.yaml");
  const app::TrialSpec spec = app::scenarioTrialSpec(sc);
  // The calibration in a worker process too, as `sweep` runs it, so that this one never renders.
  const std::vector<app::CalibrationOutcome> cals = app::runInProcesses<app::CalibrationOutcome>(
      1, 1,
      [&](int) {
        return app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, sc.seed, app::scenarioCalibration(sc));
      },
      app::encodeCalibration, app::decodeCalibration, {});
  const app::CalibrationOutcome& cal = cals.front();
  if (!cal.error.empty()) {
    state.SkipWithError(cal.error.c_str());
    return;
  }
  constexpr int kWorkers = 2, kTrials = 4;
  std::uint64_t seed = sc.seed + 100;  // BM_TwoTrialsAtOnce's trials
  for (auto _ : state) {
    const auto t0 = std::chrono::steady_clock::now();
    const std::vector<std::string> errors = app::runInProcesses<std::string>(
        kTrials, kWorkers, [&](int i) { return app::runTrial(spec, cal, seed + static_cast<std::uint64_t>(i)).error; },
        [](const std::string& e) { return e; }, [](const std::string& e) { return e; }, {},
        app::rasterizeInCallingThread);
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    seed += kTrials;
    for (const std::string& e : errors) {
      if (!e.empty()) {
        state.SkipWithError(e.c_str());
        return;
      }
    }
    state.SetIterationTime(wall);
    const double per_trial = wall / kTrials;
    state.counters["wall_s_per_trial"] = per_trial;
    state.counters["sweep_200_min"] = 200.0 * per_trial / 60.0;
  }
}

BENCHMARK(BM_TwoTrialsInWorkerProcesses)->Unit(benchmark::kSecond)->UseManualTime()->Iterations(1)->Repetitions(2);

void BM_DefaultTrial(benchmark::State& state) {
  const scenarios::Scenario sc = scenarios::loadScenario(std::string(BILLETMARK_SOURCE_DIR) + "/scenarios/nominal.yaml");
  const app::TrialSpec spec = app::scenarioTrialSpec(sc);
  const app::CalibrationOutcome cal = app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, sc.seed,
                                                           app::scenarioCalibration(sc));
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
  state.counters["sweep_200_min_cpu_bound"] = 200.0 * cpu / 2.0 / 60.0;
}

BENCHMARK(BM_DefaultTrial)->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1)->Repetitions(3);

void BM_TwoTrialsAtOnce(benchmark::State& state) {
  const scenarios::Scenario sc = scenarios::loadScenario(std::string(BILLETMARK_SOURCE_DIR) + "/scenarios/nominal.yaml");
  const app::TrialSpec spec = app::scenarioTrialSpec(sc);
  constexpr int kWorkers = 2, kTrialsEach = 2;
  std::uint64_t seed = sc.seed + 100;
  for (auto _ : state) {
    std::atomic<int> ready{0};
    std::atomic<bool> go{false};
    std::vector<std::string> errors(kWorkers);
    std::vector<std::thread> pool;
    for (int w = 0; w < kWorkers; ++w) {
      const std::uint64_t first = seed + static_cast<std::uint64_t>(w * kTrialsEach);
      pool.emplace_back([&, w, first] {
        // The calibration renders on this thread: its renderer is compiled before the timing.
        const app::CalibrationOutcome cal = app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, sc.seed,
                                                                 app::scenarioCalibration(sc));
        if (!cal.error.empty()) errors[static_cast<std::size_t>(w)] = cal.error;
        ++ready;
        while (!go.load()) std::this_thread::yield();
        for (int k = 0; k < kTrialsEach && cal.error.empty(); ++k) {
          const app::TrialResult r = app::runTrial(spec, cal, first + static_cast<std::uint64_t>(k));
          if (!r.error.empty()) errors[static_cast<std::size_t>(w)] = r.error;
        }
      });
    }
    while (ready.load() < kWorkers) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    const auto t0 = std::chrono::steady_clock::now();
    go = true;
    for (std::thread& t : pool) t.join();
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    seed += kWorkers * kTrialsEach;
    for (const std::string& e : errors) {
      if (!e.empty()) {
        state.SkipWithError(e.c_str());
        return;
      }
    }
    state.SetIterationTime(wall);
    const double per_trial = wall / (kWorkers * kTrialsEach);  // wall time per trial at the sweep's pace
    state.counters["wall_s_per_trial"] = per_trial;
    state.counters["sweep_200_min"] = 200.0 * per_trial / 60.0;
  }
}

BENCHMARK(BM_TwoTrialsAtOnce)->Unit(benchmark::kSecond)->UseManualTime()->Iterations(1)->Repetitions(2);

}  // namespace

BENCHMARK_MAIN();

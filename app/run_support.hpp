#pragma once
// What `run`, `fig9` and `sweep` share: a scenario turned into a trial, the summary of trials,
// trials run in parallel over the cores, a progress bar, gnuplot.

#include <chrono>
#include <exception>
#include <functional>
#include <limits>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "json_out.hpp"
#include "process_pool.hpp"
#include "trial.hpp"

namespace billetmark::scenarios {
struct Scenario;
}

namespace billetmark::app {

/// Linear-interpolated quantile (q in [0, 1]); NaN for an empty set.
double quantile(std::vector<double> v, double q);

struct Summary {
  int flaws = 0, detected = 0, marked = 0, fallback = 0, unmarked = 0, fully = 0, false_det = 0;
  double mean_dev_mm = 0, p95_dev_mm = 0, max_dev_mm = 0;
  std::map<std::string, int> branches;
  std::map<std::string, std::vector<double>> latency_ms;
  std::map<std::string, std::vector<DeviationBudget>> budgets;  ///< per face ("A", "B")
  std::map<std::string, int> rejects;  ///< candidate lines the 2D detectors rejected, by reason
  int missed_rejected = 0;             ///< flaws not detected where a candidate was rejected
  int alarms = 0;                      ///< operator alarms and frame problems, every trial
  line::DescriptorAlong along;
};

/// The budget's terms by name, in report order.
struct BudgetTerm {
  const char* name;
  double DeviationBudget::*mm;
};
const std::vector<BudgetTerm>& budgetTerms();
/// "face A (n flaws): relocalization -0.07 +- 0.20, ..." (mean +- standard deviation, mm).
std::string budgetLine(const std::string& face, const std::vector<DeviationBudget>& v);

/// {"matches", "median_mm", "exposure_unaccounted_ms"} (nulls without a match).
Json descriptorAlongJson(const line::DescriptorAlong& a);
/// "the descriptor's starts against the encoders': median -4.08 mm along over 39 matches, as a
/// 3D exposure 20.4 ms later than its timestamps" (or that there was no match).
std::string descriptorAlongLine(const line::DescriptorAlong& a);

Summary summarize(const std::vector<TrialResult>& trials);
Json summaryJson(const Summary& s, int trials);
Json calibrationJson(const CalibrationOutcome& c);
/// What the chalk holder's travel sensor said of a flaw's stroke: readings, on the surface,
/// bottomed out, failed reads, note (null before the stroke and where nothing was read).
Json chalkHolderJson(const line::FlawRecord& r);

/// What `billetmark replay` needs to rebuild the controller of a recorded trial.
struct SessionInfo {
  std::string scenario_file;        ///< absolute
  std::vector<std::string> sets;    ///< --set overrides, as given
  std::string mode;
  int trial = 0;
  std::uint64_t seed = 0;
  RecordedEnd end;                  ///< where the recorded run stopped
};
/// Writes dir/session.json: the info, the calibration (full precision) and the controller's
/// flaws. A write failure is a CliError.
void writeSessionJson(const std::string& dir, const SessionInfo& info, const CalibrationOutcome& cal,
                      const std::vector<line::FlawRecord>& records);

/// Runs gnuplot on a script; a missing gnuplot or a failing script is a CliError.
void gnuplot(const std::string& script);

/// A CSV cell: no commas, no double quotes.
std::string csvText(std::string s);

/// A one-line progress bar with ETA on stderr, only when stderr is a terminal and CI is not
/// set (`CI=true`). Safe to update from several threads.
class Progress {
 public:
  explicit Progress(int total);
  static bool wanted();
  void update(int done, const std::string& what);
  /// Work `unit` (0 .. total-1) is `fraction` done; the bar shows the finished units and the
  /// parts of those under way (one long trial moves the bar too).
  void partial(int unit, double fraction, const std::string& what);
  /// Work `unit` is finished (its part, if any, counts as a whole).
  void finished(int unit, const std::string& what);
  bool on() const { return on_; }

 private:
  double doneUnits() const;                          // finished and the parts under way; mutex_ held
  void draw(double done, const std::string& what);  // mutex_ held
  bool on_;
  int finished_ = 0;
  std::vector<double> parts_;
  int total_;
  std::chrono::steady_clock::time_point t0_;
  std::mutex mutex_;
};

/// Worker threads for `jobs` (0: one more than the machine's cores), at most `count`.
int workerThreads(int jobs, int count);
/// Worker processes for `jobs` (0: as many as the machine's cores), at most `count`, at least 1.
int workerProcesses(int jobs, int count);

/// Runs job(0) .. job(count - 1) on `threads` threads; result i lands at index i whatever the
/// order they finish in, so the outcome does not depend on the number of threads. `done(i, r)`
/// is called for each, one at a time. An exception from a job is rethrown (the first by index)
/// once every thread has stopped.
template <class R>
std::vector<R> runParallel(int count, int threads, const std::function<R(int)>& job,
                           const std::function<void(int, const R&)>& done);

template <class R>
std::vector<R> runParallel(int count, int threads, const std::function<R(int)>& job,
                           const std::function<void(int, const R&)>& done) {
  std::vector<R> results(static_cast<size_t>(count > 0 ? count : 0));
  std::vector<std::exception_ptr> errors(results.size());
  std::mutex mutex;
  runOnThreads(count, workerThreads(threads, count), [&](int i) {
    try {
      R r = job(i);
      std::lock_guard<std::mutex> lock(mutex);
      results[static_cast<size_t>(i)] = std::move(r);
      if (done) done(i, results[static_cast<size_t>(i)]);
    } catch (...) {
      std::lock_guard<std::mutex> lock(mutex);
      errors[static_cast<size_t>(i)] = std::current_exception();
    }
  });
  for (auto& e : errors)
    if (e) std::rethrow_exception(e);
  return results;
}

}  // namespace billetmark::app

#pragma once
// What every benchmark prints besides Google Benchmark's table: the medians (for ratios against a
// baseline run in the same process), the machine, and the process's peak RSS.
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <fstream>
#include <map>
#include <string>
#include <vector>

namespace billetmark::bench {

/// Console output as usual, plus the median of each benchmark kept for the ratios, by function
/// name ("BM_Fast") or, for benchmarks with arguments, name and arguments ("BM_Step/1"), in the
/// benchmark's own time unit.
class MedianReporter : public benchmark::ConsoleReporter {
 public:
  std::map<std::string, double> median_ms;
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const auto& r : runs)
      if (r.run_type == Run::RT_Aggregate && r.aggregate_name == "median") {
        const std::string& args = r.run_name.args;
        median_ms[r.run_name.function_name + (args.empty() ? "" : "/" + args)] = r.GetAdjustedRealTime();
      }
    ConsoleReporter::ReportRuns(runs);
  }
};

inline std::string cpuModel() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("model name", 0) == 0) return line.substr(line.find(':') + 2);
  return "unknown";
}

inline double peakRssMb() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_maxrss / 1024.0;
}

}  // namespace billetmark::bench

#include "line/metrics.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace billetmark::line {

FlawDeviation measureDeviation(const sim::FlawLine& flaw, const std::vector<ChalkSample>& chalk,
                               double chalk_width_m, const MetricsConfig& cfg) {
  FlawDeviation out;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  out.mean_abs_dev_m = out.mean_dev_m = out.start_offset_m = out.end_offset_m = nan;
  // The chalk on this face, sorted along the billet.
  std::vector<ChalkSample> pts;
  for (const ChalkSample& c : chalk) {
    if (c.face == flaw.face && std::isfinite(c.across_m) && std::isfinite(c.along_m)) pts.push_back(c);
  }
  std::sort(pts.begin(), pts.end(),
            [](const ChalkSample& a, const ChalkSample& b) { return a.along_m < b.along_m; });
  const double step = cfg.sample_step_m;
  out.samples = std::max(1, static_cast<int>(std::floor(flaw.length_m / step)) + 1);
  double sum = 0.0, sum_signed = 0.0;
  int covered = 0;
  for (int i = 0; i < out.samples; ++i) {
    const double y = flaw.start_m + std::min(i * step, flaw.length_m);
    // Chalk within half a step of y: its across position there (mean of the contacts).
    const auto lo = std::lower_bound(pts.begin(), pts.end(), y - 0.5 * step,
                                     [](const ChalkSample& c, double v) { return c.along_m < v; });
    double s = 0.0;
    int n = 0;
    for (auto it = lo; it != pts.end() && it->along_m <= y + 0.5 * step; ++it) {
      s += it->across_m;
      ++n;
    }
    if (n == 0) continue;
    const double d = s / n - flaw.across_m;
    ++out.samples_with_chalk;
    sum += std::abs(d);
    sum_signed += d;
    out.max_abs_dev_m = std::max(out.max_abs_dev_m, std::abs(d));
    if (std::abs(d) + 0.5 * flaw.width_m <= 0.5 * chalk_width_m + 1e-12) ++covered;
  }
  if (out.samples_with_chalk > 0) {
    out.mean_abs_dev_m = sum / out.samples_with_chalk;
    out.mean_dev_m = sum_signed / out.samples_with_chalk;
  }
  out.covered_fraction = static_cast<double>(covered) / out.samples;
  out.fully_covered = out.covered_fraction >= cfg.fully_covered_fraction;
  // Start and end offsets of the chalk near this flaw (its contacts within the chalk's reach).
  double first = nan, last = nan;
  for (const ChalkSample& c : pts) {
    if (std::abs(c.across_m - flaw.across_m) > chalk_width_m) continue;
    if (!std::isfinite(first)) first = c.along_m;
    last = c.along_m;
  }
  if (std::isfinite(first)) {
    out.start_offset_m = first - flaw.start_m;
    out.end_offset_m = last - (flaw.start_m + flaw.length_m);
  }
  return out;
}

}  // namespace billetmark::line

// What run, fig9 and sweep share (run_support.hpp).
#include "run_support.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <sstream>
#include <iomanip>
#include <limits>

#include "cli_error.hpp"

namespace billetmark::app {

double quantile(std::vector<double> v, double q) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(v.begin(), v.end());
  const double pos = q * (v.size() - 1);
  const size_t i = static_cast<size_t>(std::floor(pos));
  const size_t j = std::min(v.size() - 1, i + 1);
  return v[i] + (pos - i) * (v[j] - v[i]);
}

Json descriptorAlongJson(const line::DescriptorAlong& a) {
  auto num = [](double v, double q) { return std::isfinite(v) ? Json(rounded(v, q)) : Json(nullptr); };
  return {{"matches", a.matches}, {"median_mm", num(a.median_mm, 1e-3)}, {"exposure_unaccounted_ms", num(a.exposure_ms, 1e-2)}};
}

std::string descriptorAlongLine(const line::DescriptorAlong& a) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(2) << "the descriptor's starts against the encoders': ";
  if (a.matches == 0) {
    s << "no match";
    return s.str();
  }
  s << "median " << a.median_mm << " mm along over " << a.matches << " match" << (a.matches == 1 ? "" : "es");
  if (std::isfinite(a.exposure_ms)) {
    s << std::setprecision(1) << ", as a 3D exposure " << std::abs(a.exposure_ms) << " ms "
      << (a.exposure_ms >= 0 ? "later" : "earlier") << " than its timestamps";
  }
  return s.str();
}

Summary summarize(const std::vector<TrialResult>& trials) {
  Summary s;
  std::vector<double> devs;
  std::vector<const line::FlawRecord*> records;
  for (const auto& t : trials) {
    s.false_det += static_cast<int>(t.false_detections.size());
    s.alarms += static_cast<int>(t.alarms.size());
    for (const auto& c : t.rejected) ++s.rejects[pipeline::toString(c.line.reason)];
    for (const auto& f : t.flaws) {
      ++s.flaws;
      if (f.record) {
        ++s.detected;
        records.push_back(&*f.record);
        if (!f.record->fusion_branch.empty()) ++s.branches[f.record->fusion_branch];
        for (const auto& l : f.record->latencies) s.latency_ms[l.step].push_back(l.ms);
      }
      if (f.rejected_as) ++s.missed_rejected;
      if (f.outcome == "marked") ++s.marked;
      if (f.outcome == "marked_fallback") ++s.fallback;
      if (f.outcome == "unmarked") ++s.unmarked;
      if (f.deviation.fully_covered) ++s.fully;
      if (f.budget) s.budgets[sim::toString(f.truth.face)].push_back(*f.budget);
      if (std::isfinite(f.deviation.mean_abs_dev_m)) devs.push_back(f.deviation.mean_abs_dev_m * 1e3);
      s.max_dev_mm = std::max(s.max_dev_mm, f.deviation.max_abs_dev_m * 1e3);
    }
  }
  double sum = 0;
  for (double d : devs) sum += d;
  s.mean_dev_mm = devs.empty() ? std::numeric_limits<double>::quiet_NaN() : sum / devs.size();
  s.p95_dev_mm = quantile(devs, 0.95);
  s.along = line::descriptorAlong(records);
  return s;
}

const std::vector<BudgetTerm>& budgetTerms() {
  static const std::vector<BudgetTerm> terms = {{"relocalization", &DeviationBudget::relocalization_mm},
                                                {"calibration", &DeviationBudget::calibration_mm},
                                                {"transport", &DeviationBudget::transport_mm},
                                                {"refresh", &DeviationBudget::refresh_mm},
                                                {"after_refresh", &DeviationBudget::after_refresh_mm},
                                                {"chalk", &DeviationBudget::chalk_mm}};
  return terms;
}

namespace {
struct MeanSd {
  double mean = 0, sd = 0;
};
MeanSd meanSd(const std::vector<DeviationBudget>& v, double DeviationBudget::*term) {
  MeanSd m;
  if (v.empty()) return m;
  for (const auto& b : v) m.mean += b.*term;
  m.mean /= v.size();
  for (const auto& b : v) m.sd += std::pow(b.*term - m.mean, 2);
  m.sd = std::sqrt(m.sd / v.size());
  return m;
}
}  // namespace

std::string budgetLine(const std::string& face, const std::vector<DeviationBudget>& v) {
  std::string out = "face " + face + " (" + std::to_string(v.size()) + " flaws):";
  const char* sep = "";
  for (const BudgetTerm& t : budgetTerms()) {
    const MeanSd m = meanSd(v, t.mm);
    char buf[96];
    std::snprintf(buf, sizeof buf, "%s %s %+.2f +- %.2f", sep, t.name, m.mean, m.sd);
    out += buf;
    sep = ",";
  }
  return out;
}

Json chalkHolderJson(const line::FlawRecord& r) {
  if (r.chalk_readings == 0 && r.chalk_read_failures == 0 && r.chalk_note.empty()) return nullptr;
  Json j = {{"readings", r.chalk_readings},
            {"on_surface", r.chalk_touching},
            {"bottomed_out", r.chalk_bottomed},
            {"read_failures", r.chalk_read_failures}};
  j["on_surface_fraction"] = r.chalk_readings > 0 ? Json(rounded(static_cast<double>(r.chalk_touching) / r.chalk_readings, 1e-4)) : Json(nullptr);
  if (r.chalk_touching > 0) {
    j["compression_mm"] = {{"mean", rounded(r.chalk_compression_sum_m / r.chalk_touching * 1e3, 1e-4)},
                           {"min", rounded(r.chalk_compression_min_m * 1e3, 1e-4)},
                           {"max", rounded(r.chalk_compression_max_m * 1e3, 1e-4)}};
  } else {
    j["compression_mm"] = nullptr;
  }
  j["note"] = r.chalk_note;
  return j;
}

Json summaryJson(const Summary& s, int trials) {
  auto num = [](double v) { return std::isfinite(v) ? Json(rounded(v, 1e-4)) : Json(nullptr); };
  Json j;
  j["trials"] = trials;
  j["flaws"] = s.flaws;
  j["detected"] = s.detected;
  j["false_detections"] = s.false_det;
  j["marked"] = s.marked;
  j["marked_fallback"] = s.fallback;
  j["unmarked"] = s.unmarked;
  j["fully_covered"] = s.fully;
  // What the 2D detectors saw and did not report: every rejected candidate line by reason, and
  // the flaws not detected that one of them lay on (their `rejected_as`).
  Json rej = Json::object();
  for (const auto& [k, v] : s.rejects) rej[k] = v;
  j["detection_rejects"] = rej;
  j["not_detected_but_rejected"] = s.missed_rejected;
  j["mean_dev_mm"] = num(s.mean_dev_mm);
  j["p95_dev_mm"] = num(s.p95_dev_mm);
  j["max_dev_mm"] = num(s.max_dev_mm);
  Json br = Json::object();
  for (const auto& [k, v] : s.branches) br[k] = v;
  j["fusion_branches"] = br;
  j["descriptor_along"] = descriptorAlongJson(s.along);
  Json lat = Json::object();
  for (const auto& [k, v] : s.latency_ms) {
    lat[k] = {{"median_ms", num(quantile(v, 0.5))},
              {"p95_ms", num(quantile(v, 0.95))},
              {"max_ms", num(*std::max_element(v.begin(), v.end()))}};
  }
  j["latency"] = lat;
  // Where the signed deviation came from, by the twin's truth (DeviationBudget), per face.
  Json bud = Json::object();
  for (const auto& [face, v] : s.budgets) {
    Json f;
    f["flaws"] = static_cast<int>(v.size());
    for (const BudgetTerm& t : budgetTerms()) {
      const MeanSd m = meanSd(v, t.mm);
      f[t.name] = {{"mean", rounded(m.mean, 1e-4)}, {"sd", rounded(m.sd, 1e-4)}};
    }
    bud[face] = f;
  }
  j["audit_budget_mm"] = bud;
  return j;
}

Json calibrationJson(const CalibrationOutcome& c) {
  return {{"points", c.points},
          {"placements", c.placements},
          {"flagged", c.flagged},
          {"rms_mm", rounded(c.rms_mm, 1e-4)},
          {"R", mat(c.cam3d_to_manip.R)},
          {"t_mm", vec(c.cam3d_to_manip.t, 1e3, 1e-3)},
          {"static_2d_rms_mm", {{"A", rounded(c.static_rms_a_mm, 1e-4)}, {"B", rounded(c.static_rms_b_mm, 1e-4)}}},
          {"audit_angle_to_truth_deg", rounded(c.angle_to_truth_deg, 1e-4)},
          {"audit_translation_to_truth_mm", rounded(c.translation_to_truth_mm, 1e-3)}};
}

void gnuplot(const std::string& script) {
  const std::string cmd = "gnuplot '" + script + "' 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) throw CliError("cannot run gnuplot (install gnuplot-nox)");
  std::string out;
  char buf[256];
  while (fgets(buf, sizeof buf, p)) out += buf;
  const int rc = pclose(p);
  if (rc != 0) throw CliError("gnuplot failed on " + script + ": " + out);
}

std::string csvText(std::string s) {
  std::replace(s.begin(), s.end(), '"', '\'');
  std::replace(s.begin(), s.end(), ',', ';');
  std::replace(s.begin(), s.end(), '\n', ' ');
  return s;
}

Progress::Progress(int total) : on_(wanted()), total_(total), t0_(std::chrono::steady_clock::now()) {}

bool Progress::wanted() {
  const char* ci = std::getenv("CI");
  return isatty(STDERR_FILENO) && !(ci && std::string(ci) == "true");
}

void Progress::update(int done, const std::string& what) {
  if (!on_) return;
  std::lock_guard<std::mutex> lock(mutex_);
  finished_ = done;
  draw(done, what);
  if (done == total_) std::cerr << "\n";
}

void Progress::partial(int unit, double fraction, const std::string& what) {
  if (!on_ || unit < 0 || unit >= total_) return;
  std::lock_guard<std::mutex> lock(mutex_);
  if (parts_.size() < static_cast<size_t>(total_)) parts_.resize(static_cast<size_t>(total_), 0.0);
  parts_[static_cast<size_t>(unit)] = std::clamp(fraction, 0.0, 1.0);
  draw(doneUnits(), what);
}

void Progress::finished(int unit, const std::string& what) {
  if (!on_) return;
  std::lock_guard<std::mutex> lock(mutex_);
  if (unit >= 0 && static_cast<size_t>(unit) < parts_.size()) parts_[static_cast<size_t>(unit)] = 0.0;
  ++finished_;
  draw(doneUnits(), what);
  if (finished_ == total_) std::cerr << "\n";
}

double Progress::doneUnits() const {
  double under_way = 0.0;
  for (double f : parts_) under_way += f;
  return std::min<double>(total_, finished_ + under_way);
}

void Progress::draw(double done, const std::string& what) {
  const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
  const double eta = done > 0 ? el / done * (total_ - done) : 0.0;
  const int w = 30, fill = total_ ? static_cast<int>(w * done / total_) : w;
  std::cerr << "\r[" << std::string(static_cast<size_t>(fill), '#')
            << std::string(static_cast<size_t>(w - fill), '.') << "] " << finished_ << "/" << total_ << " ";
  if (done > finished_ + 1e-9) std::cerr << "(" << static_cast<int>(100.0 * done / total_) << "%) ";
  std::cerr << what << "  ETA " << static_cast<int>(eta) << " s   " << std::flush;
}

int workerThreads(int jobs, int count) {
  // By default one trial more than there are cores: a trial's thread waits while the renderer's
  // own threads shade its frames, and the extra trial fills those gaps (a 24-trial sweep on 2
  // cores: 112 s with 3 at a time, 116.5 s with 2, 112.6 s with 4; the same CPU time).
  const int n = jobs > 0 ? jobs : static_cast<int>(std::thread::hardware_concurrency()) + 1;
  return std::max(1, std::min(n, count));
}

int workerProcesses(int jobs, int count) {
  // As many as the cores: each process rasterizes in its trial's own thread (LP_NUM_THREADS=0),
  // so nothing waits on another thread's frames (24 trials on 2 cores: 100.0 s with 2 processes,
  // 101.7 s with 3).
  const int n = jobs > 0 ? jobs : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  return std::max(1, std::min(n, count));
}

}  // namespace billetmark::app

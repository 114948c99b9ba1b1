// What the billet's motion after a 3D frame leaves at the chalk, from the twin's truth alone (no
// sensors, no controller): the bound on the pose refresh's tracking (`refresh.track`).
//
// The 3D camera takes frames back to back, one every --frame-s (0.7); a frame's pose is known
// --latency-s after it was taken (0.8: the acquisition and the fit in its 100 ms quantum, as the
// controller charges it by default). At every instant the chalk uses the latest
// known pose, either held as it was or extrapolated from the last two (a fraction alpha of the
// velocity they give). The error is the across-face displacement of the face centre under the
// chalk between its true position and the one so predicted, on both faces, over the middle of the
// billet (1 m from either end). Trials use the seeds `billetmark run` gives them.
//
// The last row times the frames to the billet's support changes instead: back to back, except
// that a frame which would straddle the moment the head or the tail is --event-offset-m past a
// roller (0.16: where the twin's billet rocks, read off --trace) waits for it.
//
//   refresh_bound SCENARIO [--trials N] [--frame-s S] [--latency-s S] [--event-offset-m M]
//                 [--trace FILE]
//
// --trace writes the first trial's samples as CSV: time, the billet's head and tail along the
// line, the rollers under it, the roll of the section under the chalk (its face A's across
// direction against the world's X) and the error of the held pose on face A.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <string>
#include <vector>

#include "scenarios/scenario.hpp"
#include "sim/scene.hpp"
#include "sim/twin.hpp"
#include "trial.hpp"

namespace bm = billetmark;

namespace {

struct Sample {
  double t;
  Eigen::Isometry3d pose;
  double travel_m;
};

int usage(const char* why) {
  std::fprintf(stderr, "refresh_bound: %s\nusage: refresh_bound SCENARIO [--trials N] [--frame-s S] [--latency-s S] [--event-offset-m M] [--trace FILE]\n", why);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) return usage("no scenario");
  int trials = 4;
  double frame_s = 0.7, latency_s = 0.8;
  std::string trace_path;
  double event_offset_m = 0.16;
  for (int i = 2; i < argc; ++i) {
    const bool has_value = i + 1 < argc;
    if (!std::strcmp(argv[i], "--trials") && has_value) {
      trials = std::atoi(argv[++i]);
    } else if (!std::strcmp(argv[i], "--frame-s") && has_value) {
      frame_s = std::atof(argv[++i]);
    } else if (!std::strcmp(argv[i], "--latency-s") && has_value) {
      latency_s = std::atof(argv[++i]);
    } else if (!std::strcmp(argv[i], "--event-offset-m") && has_value) {
      event_offset_m = std::atof(argv[++i]);
    } else if (!std::strcmp(argv[i], "--trace") && has_value) {
      trace_path = argv[++i];
    } else {
      return usage((std::string("unknown or incomplete option ") + argv[i]).c_str());
    }
  }
  if (trials < 1 || !(frame_s > 0.0) || !(latency_s >= 0.0)) return usage("--trials >= 1, --frame-s > 0, --latency-s >= 0");
  bm::scenarios::Scenario sc;
  try {
    sc = bm::scenarios::loadScenario(argv[1]);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "refresh_bound: %s\n", e.what());
    return 2;
  }
  const bm::app::TrialSpec spec = bm::app::scenarioTrialSpec(sc);
  const std::string problems = spec.validate();
  if (!problems.empty()) {
    std::fprintf(stderr, "refresh_bound: %s\n", problems.c_str());
    return 2;
  }
  constexpr double kSampleS = 0.05;
  const int frame_k = std::max(1, static_cast<int>(std::lround(frame_s / kSampleS)));
  const int latency_k = static_cast<int>(std::lround(latency_s / kSampleS));
  const std::vector<double> alphas = {0.0, 0.25, 0.5, 1.0};
  std::vector<std::vector<double>> errors(alphas.size());
  std::vector<double> timed_errors;  // held, frames timed to the rollers coming on and off
  std::FILE* trace_out = nullptr;
  if (!trace_path.empty()) {
    trace_out = std::fopen(trace_path.c_str(), "w");
    if (!trace_out) return usage(("cannot write " + trace_path).c_str());
    std::fprintf(trace_out, "t_s,head_y_m,tail_y_m,rollers_under,section_roll_deg,held_error_a_mm\n");
  }
  for (int trial = 0; trial < trials; ++trial) {
    const bm::sim::TwinConfig cfg = bm::app::trialLineConfig(spec).twin;  // the rollers as a trial lays them
    bm::sim::Twin twin(cfg, sc.seed * 1000 + static_cast<std::uint64_t>(trial));
    const int id = twin.addBillet(spec.billet, {}, spec.head_start_y_m);
    const double chalk_y = cfg.line.chalk_y_m;
    std::vector<Sample> trace;
    const double t_max = 2.0 * (chalk_y - spec.head_start_y_m + spec.billet.length_m + 1.0) /
                         std::max(1e-3, cfg.line.roller_surface_speed_m_s);
    while (twin.timeS() < t_max) {
      twin.stepFor(kSampleS);
      trace.push_back({twin.timeS(), twin.billetPose(id), twin.billetTravel(id)});
      if (spec.head_start_y_m + trace.back().travel_m - spec.billet.length_m > chalk_y + 0.5) break;
    }
    // The billet's support changes: its head or tail event_offset_m past a roller. Frames back to
    // back, except that a frame which would straddle a change waits for it.
    std::vector<int> events;
    for (const bm::sim::RollerTruth& r : twin.rollers()) {
      for (const double end_offset : {0.0, -spec.billet.length_m}) {
        for (std::size_t i = 0; i < trace.size(); ++i) {
          if (spec.head_start_y_m + trace[i].travel_m + end_offset >= r.y_m + event_offset_m) {
            if (i > 0) events.push_back(static_cast<int>(i));
            break;
          }
        }
      }
    }
    std::sort(events.begin(), events.end());
    std::vector<int> known_frame(trace.size(), -1);  // per sample: the latest timed frame known
    {
      std::vector<int> starts;
      for (int st = 0; st < static_cast<int>(trace.size());) {
        for (const int e : events) {
          if (e > st && e < st + frame_k) {
            st = e;
            break;
          }
        }
        starts.push_back(st);
        st += frame_k;
      }
      std::size_t k = 0;
      int latest = -1;
      for (std::size_t i = 0; i < trace.size(); ++i) {
        while (k < starts.size() && starts[k] + latency_k <= static_cast<int>(i)) latest = starts[k++];
        known_frame[i] = latest;
      }
    }
    for (std::size_t i = 0; i < trace.size(); ++i) {
      const double along = spec.head_start_y_m + trace[i].travel_m - chalk_y;  // section under the chalk
      if (along < 1.0 || along > spec.billet.length_m - 1.0) continue;
      int j = static_cast<int>(i) - latency_k;  // the latest frame whose pose is known by now
      if (j < 0) continue;
      j -= j % frame_k;
      const int jp = j - frame_k;
      if (jp < 0) continue;
      const bm::sim::BilletGeometry& g = spec.billet;
      const Eigen::Isometry3d& T = trace[i].pose;
      for (const bm::sim::BilletFace face : {bm::sim::BilletFace::kA, bm::sim::BilletFace::kB}) {
        // The face centre of the section under the chalk, and the face's across direction there.
        const auto point = [&](double across_m) {
          return bm::sim::deformBilletPoint(g, bm::sim::facePointStraight(g, face, across_m, along));
        };
        const Eigen::Vector3d p = point(0.5 * g.width_m);
        const Eigen::Vector3d across = (T.linear() * (point(0.5 * g.width_m + 1e-3) - point(0.5 * g.width_m - 1e-3))).normalized();
        const Eigen::Vector3d truth = T * p;
        const Eigen::Vector3d last = trace[static_cast<std::size_t>(j)].pose * p;
        const Eigen::Vector3d before = trace[static_cast<std::size_t>(jp)].pose * p;
        const double ahead = (trace[i].t - trace[static_cast<std::size_t>(j)].t) /
                             (trace[static_cast<std::size_t>(j)].t - trace[static_cast<std::size_t>(jp)].t);
        for (std::size_t a = 0; a < alphas.size(); ++a) {
          const Eigen::Vector3d predicted = last + alphas[a] * ahead * (last - before);
          errors[a].push_back((truth - predicted).dot(across));
        }
        if (known_frame[i] >= 0) {
          timed_errors.push_back((truth - trace[static_cast<std::size_t>(known_frame[i])].pose * p).dot(across));
        }
        if (trace_out && trial == 0 && face == bm::sim::BilletFace::kA) {
          const double head_y = spec.head_start_y_m + trace[i].travel_m;
          const double tail_y = head_y - g.length_m;
          int under = 0;
          for (const bm::sim::RollerTruth& r : twin.rollers()) under += (r.y_m >= tail_y && r.y_m <= head_y) ? 1 : 0;
          std::fprintf(trace_out, "%.3f,%.4f,%.4f,%d,%.4f,%.4f\n", trace[i].t, head_y, tail_y, under,
                       std::atan2(across.z(), across.x()) * 180.0 / M_PI, 1e3 * (truth - last).dot(across));
        }
      }
    }
  }
  if (trace_out) std::fclose(trace_out);
  std::printf("%s: %d trial(s), a 3D frame every %.2f s, its pose known %.2f s after it\n", argv[1], trials, frame_s,
              latency_s);
  std::printf("%-34s %8s %10s %10s %10s\n", "chalk's pose", "points", "rms mm", "p95 mm", "max mm");
  errors.push_back(timed_errors);
  for (std::size_t a = 0; a < errors.size(); ++a) {
    std::vector<double> mag;
    double ss = 0.0;
    for (const double e : errors[a]) {
      mag.push_back(std::abs(e));
      ss += e * e;
    }
    if (mag.empty()) {
      std::printf("no point of the billet passed the chalk\n");
      return 1;
    }
    std::sort(mag.begin(), mag.end());
    char label[64];
    if (a == alphas.size()) {
      std::snprintf(label, sizeof label, "held, frames timed to the rollers");
    } else if (alphas[a] == 0.0) {
      std::snprintf(label, sizeof label, "the latest, held");
    } else {
      std::snprintf(label, sizeof label, "extrapolated, %.0f%% of the velocity", 100.0 * alphas[a]);
    }
    std::printf("%-34s %8zu %10.3f %10.3f %10.3f\n", label, mag.size(), 1e3 * std::sqrt(ss / mag.size()),
                1e3 * mag[mag.size() * 95 / 100], 1e3 * mag.back());
  }
  return 0;
}

#include "scenarios/scenario.hpp"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <optional>
#include <sstream>

#include "scenarios/config_error.hpp"

namespace billetmark::scenarios {
namespace {

/// A leaf of the scenario tree with where it came from.
struct Leaf {
  YAML::Node node;
  std::string origin;
};
using Leaves = std::map<std::string, Leaf>;

std::string where(const Leaf& l, const std::string& key) {
  if (l.origin == "--set") return "--set " + key;  // a command-line override has no file line
  const int line = l.node.Mark().line >= 0 ? l.node.Mark().line + 1 : 0;
  return l.origin + (line > 0 ? ":" + std::to_string(line) : std::string()) + ": " + key;
}

void flatten(const YAML::Node& n, const std::string& prefix, const std::string& origin, Leaves& out) {
  if (n.IsMap()) {
    for (const auto& kv : n) {
      const std::string key = kv.first.as<std::string>();
      flatten(kv.second, prefix.empty() ? key : prefix + "." + key, origin, out);
    }
  } else {
    out[prefix] = Leaf{n, origin};
  }
}

YAML::Node loadYaml(const std::string& text, const std::string& origin) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(origin + ":" + std::to_string(e.mark.line + 1) + ": not valid YAML: " + e.msg);
  }
  if (!root.IsMap()) throw ConfigError(origin + ": expected a YAML mapping at the top level");
  return root;
}

std::string readFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw ConfigError(path + ": cannot open the scenario file");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// The leaves of a file with its `base:` chain resolved (the file's own keys win).
Leaves resolve(const std::string& text, const std::string& origin, int depth) {
  if (depth > 8) throw ConfigError(origin + ": base: chain deeper than 8 files (a cycle?)");
  const YAML::Node root = loadYaml(text, origin);
  Leaves out;
  if (root["base"]) {
    if (!root["base"].IsScalar()) throw ConfigError(where({root["base"], origin}, "base") + ": expected a file name");
    std::filesystem::path base = root["base"].as<std::string>();
    if (base.is_relative()) base = std::filesystem::path(origin).parent_path() / base;
    out = resolve(readFile(base.string()), base.string(), depth + 1);
  }
  Leaves own;
  flatten(root, "", origin, own);
  own.erase("base");
  for (auto& [k, v] : own) out[k] = v;
  return out;
}

struct Field {
  using Setter = std::function<void(Scenario&, const Leaf&, const std::string&)>;
  Field(Setter s, std::optional<NumericKey> r = std::nullopt) : set(std::move(s)), range(std::move(r)) {}
  Setter set;
  std::optional<NumericKey> range;  ///< number() and integer() keys: their accepted range
};

double toNumber(const Leaf& l, const std::string& key) {
  try {
    const double v = l.node.as<double>();
    if (!std::isfinite(v)) throw ConfigError(where(l, key) + ": must be finite");
    return v;
  } catch (const YAML::Exception&) {
    throw ConfigError(where(l, key) + ": expected a number");
  }
}

Field number(double Scenario::*m, double lo, double hi) {
  return {[=](Scenario& s, const Leaf& l, const std::string& key) {
            const double v = toNumber(l, key);
            if (v < lo || v > hi) {
              std::ostringstream msg;
              msg << where(l, key) << ": " << v << " is out of range [" << lo << ", " << hi << "]";
              throw ConfigError(msg.str());
            }
            s.*m = v;
          },
          NumericKey{"", lo, hi, false}};
}

Field integer(int Scenario::*m, int lo, int hi) {
  return {[=](Scenario& s, const Leaf& l, const std::string& key) {
    const double v = toNumber(l, key);
    if (v != std::floor(v) || v < lo || v > hi) {
      throw ConfigError(where(l, key) + ": expected an integer in [" + std::to_string(lo) + ", " +
                        std::to_string(hi) + "]");
    }
    s.*m = static_cast<int>(v);
  },
          NumericKey{"", static_cast<double>(lo), static_cast<double>(hi), true}};
}

/// An expect: bound on a count: an integer from 0 to a million.
Field expectCount(std::optional<int> ScenarioExpect::*m) {
  return {[=](Scenario& s, const Leaf& l, const std::string& key) {
    const double v = toNumber(l, key);
    if (v != std::floor(v) || v < 0 || v > 1e6) throw ConfigError(where(l, key) + ": expected an integer in [0, 1000000]");
    s.expect.*m = static_cast<int>(v);
  }};
}

Field choice(std::string Scenario::*m, std::vector<std::string> allowed) {
  return {[=](Scenario& s, const Leaf& l, const std::string& key) {
    const std::string v = l.node.IsScalar() ? l.node.as<std::string>() : std::string();
    for (const auto& a : allowed) {
      if (a == v) {
        s.*m = v;
        return;
      }
    }
    std::string list;
    for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
    throw ConfigError(where(l, key) + ": '" + v + "' is not one of " + list);
  }};
}

Field boolean(bool Scenario::*m) {
  return {[=](Scenario& s, const Leaf& l, const std::string& key) {
    const std::string v = l.node.IsScalar() ? l.node.as<std::string>() : std::string();
    if (v == "true") {
      s.*m = true;
    } else if (v == "false") {
      s.*m = false;
    } else {
      throw ConfigError(where(l, key) + ": expected true or false, got '" + v + "'");
    }
  }};
}

Field vec3(std::vector<double> Scenario::*m, double lo, double hi) {
  return {[=](Scenario& s, const Leaf& l, const std::string& key) {
    if (!l.node.IsSequence() || l.node.size() != 3) throw ConfigError(where(l, key) + ": expected [x, y, z]");
    std::vector<double> v;
    for (const auto& e : l.node) {
      const double x = toNumber({e, l.origin}, key);
      if (x < lo || x > hi) throw ConfigError(where(l, key) + ": out of range");
      v.push_back(x);
    }
    s.*m = v;
  }};
}

Field expectNumber(std::optional<double> ScenarioExpect::*m) {
  return {[=](Scenario& s, const Leaf& l, const std::string& key) { s.expect.*m = toNumber(l, key); }};
}

const std::map<std::string, Field>& schema() {
  static const std::map<std::string, Field> f = {
      {"name", {[](Scenario& s, const Leaf& l, const std::string&) { s.name = l.node.as<std::string>(); }}},
      {"seed", {[](Scenario& s, const Leaf& l, const std::string& k) {
         const double v = toNumber(l, k);
         if (v < 0 || v != std::floor(v)) throw ConfigError(where(l, k) + ": expected a non-negative integer");
         s.seed = static_cast<std::uint64_t>(v);
       }}},
      {"trials", integer(&Scenario::trials, 1, 100000)},
      {"mode", choice(&Scenario::mode, {"none", "projection", "descriptor", "fused", "line"})},
      {"latency.model", choice(&Scenario::latency, {"measured", "zero", "fixed_ms"})},
      {"latency.fixed_ms", number(&Scenario::fixed_latency_ms, 0, 60000)},
      {"latency.quantum_ms", number(&Scenario::latency_quantum_ms, 0, 10000)},
      {"line.speed_m_s", number(&Scenario::speed_m_s, 0.01, 5.0)},
      {"line.chalk_offset_m", number(&Scenario::chalk_offset_m, 0.3, 20.0)},
      {"billet.length_m", number(&Scenario::billet_length_m, 3.0, 20.0)},
      {"billet.count", integer(&Scenario::billets, 1, 20)},
      {"billet.gap_m", number(&Scenario::gap_m, 0.05, 20.0)},
      {"billet.bow_mm", number(&Scenario::bow_mm, -50, 50)},
      {"billet.twist_deg_per_m", number(&Scenario::twist_deg_per_m, -5, 5)},
      {"billet.corner_radius_mm", number(&Scenario::corner_radius_mm, 0, 20)},
      {"billet.width_mm", number(&Scenario::billet_width_mm, 80, 250)},
      {"flaws.per_billet", integer(&Scenario::flaws_per_billet, 0, 40)},
      {"flaws.faces", choice(&Scenario::faces, {"random", "A", "B", "pairs"})},
      {"flaws.min_length_mm", number(&Scenario::flaw_min_length_mm, 5, 2000)},
      {"flaws.max_length_mm", number(&Scenario::flaw_max_length_mm, 5, 2000)},
      {"flaws.min_width_mm", number(&Scenario::flaw_min_width_mm, 0.1, 5)},
      {"flaws.max_width_mm", number(&Scenario::flaw_max_width_mm, 0.1, 5)},
      {"flaws.min_contrast", number(&Scenario::flaw_min_contrast, 0.05, 20)},
      {"flaws.max_contrast", number(&Scenario::flaw_max_contrast, 0.05, 20)},
      {"flaws.head_margin_mm", number(&Scenario::flaw_head_margin_mm, 0, 20000)},
      {"flaws.tail_margin_mm", number(&Scenario::flaw_tail_margin_mm, 0, 20000)},
      {"flaws.at_ends", boolean(&Scenario::flaws_at_ends)},
      {"perturbations.roller_height_sigma_mm", number(&Scenario::roller_height_sigma_mm, 0, 20)},
      {"perturbations.roller_lateral_sigma_mm", number(&Scenario::roller_lateral_sigma_mm, 0, 20)},
      {"perturbations.roller_eccentricity_sigma_mm", number(&Scenario::roller_eccentricity_sigma_mm, 0, 10)},
      {"perturbations.groove_asymmetry_sigma_deg", number(&Scenario::groove_asymmetry_sigma_deg, 0, 10)},
      {"perturbations.fixed_installation", boolean(&Scenario::fixed_installation)},
      {"perturbations.push_force_sigma_n", vec3(&Scenario::push_force_sigma_n, 0, 1e5)},
      {"perturbations.push_torque_sigma_nm", vec3(&Scenario::push_torque_sigma_nm, 0, 1e5)},
      {"perturbations.scale", number(&Scenario::perturbation_scale, 0, 10)},
      {"sensors.trigger_every_mm", number(&Scenario::trigger_every_mm, 10, 1000)},
      {"sensors.trigger_from_head", boolean(&Scenario::trigger_from_head)},
      {"sensors.e1_at_detection_eye", boolean(&Scenario::e1_at_detection_eye)},
      {"sensors.latch_eyes", boolean(&Scenario::latch_eyes)},
      {"sensors.acquisition_ms", number(&Scenario::acquisition_ms, 0, 10000)},
      {"sensors.camera3d_exposure_delay_ms", number(&Scenario::camera3d_exposure_delay_ms, 0, 10000)},
      {"sensors.camera3d_stamps_exposure", boolean(&Scenario::camera3d_stamps_exposure)},
      {"sensors.camera3d_fail_probability", number(&Scenario::camera3d_fail_probability, 0, 1)},
      {"sensors.chalk_sensor", boolean(&Scenario::chalk_sensor)},
      {"sensors.chalk_sensor_fail_probability", number(&Scenario::chalk_sensor_fail_probability, 0, 1)},
      {"sensors.camera2d_drop_probability", number(&Scenario::camera2d_drop_probability, 0, 1)},
      {"sensors.depth_noise_mm", number(&Scenario::depth_noise_mm, 0, 5)},
      {"sensors.e1_slip_fraction", number(&Scenario::e1_slip_fraction, 0, 0.2)},
      {"sensors.e1_slip_sigma", number(&Scenario::e1_slip_sigma, 0, 0.1)},
      {"sensors.e2_slip_fraction", number(&Scenario::e2_slip_fraction, 0, 0.2)},
      {"sensors.e2_slip_sigma", number(&Scenario::e2_slip_sigma, 0, 0.1)},
      {"sensors.encoder_slip_correlation_m", number(&Scenario::encoder_slip_correlation_m, 0.01, 100)},
      {"sensors.intensity_gain", number(&Scenario::intensity_gain, 0.05, 20)},
      {"sensors.mt_gain_db", number(&Scenario::mt_gain_db, -20, 30)},
      {"detection.max_width_mm", number(&Scenario::detection_max_width_mm, 0.5, 30)},
      {"detection.track_face_edges", boolean(&Scenario::track_face_edges)},
      {"detection.edge_search_mm", number(&Scenario::edge_search_mm, 1, 100)},
      {"detection.edge_pair_tolerance_mm", number(&Scenario::edge_pair_tolerance_mm, 0, 20)},
      {"detection.edge_step_tolerance_mm", number(&Scenario::edge_step_tolerance_mm, 0, 20)},
      {"detection.edge_step_balance", number(&Scenario::edge_step_balance, 0, 1)},
      {"detection.edge_peak_ratio", number(&Scenario::edge_peak_ratio, 1, 5)},
      {"detection.edge_single_band_near_mm", number(&Scenario::edge_single_band_near_mm, 0, 20)},
      {"detection.edge_single_band_far_mm", number(&Scenario::edge_single_band_far_mm, 0.5, 50)},
      {"detection.edge_single_face_ratio", number(&Scenario::edge_single_face_ratio, 1, 10)},
      {"detection.perspective", boolean(&Scenario::x2d_perspective)},
      {"detection.tail_frames_grace_ms", number(&Scenario::tail_frames_grace_ms, 0, 10000)},
      {"detection.coverage_tolerance_mm", number(&Scenario::coverage_tolerance_mm, 0, 1000)},
      {"detection.e1_standstill_ms", number(&Scenario::e1_standstill_ms, 1, 10000)},
      {"line.pose_refresh", boolean(&Scenario::pose_refresh)},
      {"line.e1_scale_from_e2", boolean(&Scenario::e1_scale_from_e2)},
      {"line.e1_scale_min_travel_m", number(&Scenario::e1_scale_min_travel_m, 0.01, 20)},
      {"line.e1_scale_max_deviation", number(&Scenario::e1_scale_max_deviation, 0.001, 0.4)},
      {"descriptor.h1", number(&Scenario::descriptor_h1, 0.01, 2)},
      {"descriptor.grid", integer(&Scenario::descriptor_grid, 1, 16)},
      {"descriptor.harmonic_m", integer(&Scenario::descriptor_harmonic_m, 1, 8)},
      {"descriptor.cell_mm", number(&Scenario::descriptor_cell_mm, 0.8, 20)},
      {"descriptor.smooth_mm", number(&Scenario::descriptor_smooth_mm, 0, 5)},
      {"descriptor.search_half_mm", number(&Scenario::descriptor_search_half_mm, 0.5, 50)},
      {"descriptor.search_half_along_mm", number(&Scenario::descriptor_search_half_along_mm, 0, 50)},
      {"descriptor.mask_half_width_mm", number(&Scenario::descriptor_mask_half_width_mm, 0, 20)},
      {"descriptor.refine_grid", integer(&Scenario::descriptor_refine_grid, 0, 32)},
      {"descriptor.refine_half_mm", number(&Scenario::descriptor_refine_half_mm, 0, 10)},
      {"fusion.h2_mm", number(&Scenario::fusion_h2_mm, 0.01, 100)},
      {"fusion.along_from_descriptor", boolean(&Scenario::fusion_along_from_descriptor)},
      {"marking.overdraw_mm", number(&Scenario::overdraw_mm, 0, 100)},
      {"marking.pen_lead_ms", number(&Scenario::pen_lead_ms, 0, 5000)},
      {"marking.lift_lead_ms", number(&Scenario::lift_lead_ms, 0, 5000)},
      {"marking.move_speed_m_s", number(&Scenario::move_speed_m_s, 0.01, 5)},
      {"marking.press_depth_mm", number(&Scenario::press_depth_mm, 0, 50)},
      {"marking.chalk_width_mm", number(&Scenario::chalk_width_mm, 1, 30)},
      {"marking.chalk_contact_min_mm", number(&Scenario::chalk_contact_min_mm, 0, 50)},
      {"marking.chalk_min_contact_fraction", number(&Scenario::chalk_min_contact_fraction, 0, 1)},
      {"marking.max_late_start_mm", number(&Scenario::max_late_start_mm, 0, 100000)},
      {"marking.fallback_margin_mm", number(&Scenario::fallback_margin_mm, 0, 100000)},
      {"marking.stroke_gap_mm", number(&Scenario::stroke_gap_mm, 0, 100000)},
      {"marking.preposition", boolean(&Scenario::preposition)},
      {"sensors.acquisition_timeout_ms", number(&Scenario::acquisition_timeout_ms, 1, 60000)},
      {"sensors.latch_retry_s", number(&Scenario::latch_retry_s, 0, 3600)},
      {"sensors.busy_camera_max_mm", number(&Scenario::busy_camera_max_mm, 0, 10000)},
      {"relocalization.line_frames", integer(&Scenario::line_frames, 2, 50)},
      {"relocalization.projection_scale", choice(&Scenario::projection_scale, {"nominal", "measured"})},
      {"refresh.lead_s", number(&Scenario::refresh_lead_s, 0.1, 60)},
      {"refresh.min_s", number(&Scenario::refresh_min_s, 0.0, 60)},
      {"refresh.guard_s", number(&Scenario::refresh_guard_s, 0.0, 60)},
      {"refresh.max_shift_mm", number(&Scenario::refresh_max_shift_mm, 0.1, 200)},
      {"refresh.crop_half_mm", number(&Scenario::refresh_crop_half_mm, 20, 2000)},
      {"refresh.twist", boolean(&Scenario::refresh_twist)},
      {"refresh.track", boolean(&Scenario::refresh_track)},
      {"refresh.twist_inlier_mm", number(&Scenario::refresh_twist_inlier_mm, 0.05, 20)},
      {"refresh.twist_min_points", integer(&Scenario::refresh_twist_min_points, 3, 10000000)},
      {"refresh.pixel_step", integer(&Scenario::refresh_pixel_step, 1, 8)},
      {"refresh.quantum_ms", number(&Scenario::refresh_quantum_ms, 0, 10000)},
      {"calibration.points", integer(&Scenario::calibration_points, 4, 40)},
      {"calibration.picking_error_mm", number(&Scenario::picking_error_mm, 0, 100)},
      {"calibration.static_picking_error_mm", number(&Scenario::static_picking_error_mm, 0, 100)},
      {"calibration.approach_m", number(&Scenario::calibration_approach_m, 0, 10)},
      {"calibration.approach_speed_m_s", number(&Scenario::calibration_approach_speed_m_s, 0.01, 5.0)},
      {"calibration.placements", integer(&Scenario::calibration_placements, 1, 20)},
      {"calibration.placement_spacing_m", number(&Scenario::calibration_placement_spacing_m, 0, 5)},
      {"calibration.dot_min_increase", integer(&Scenario::calibration_dot_min_increase, 1, 255)},
      {"calibration.dot_window_half_px", integer(&Scenario::calibration_dot_window_half_px, 2, 50)},
      {"calibration.dot_depth_gate_mm", number(&Scenario::calibration_dot_depth_gate_mm, 0.01, 100)},
      {"calibration.dot_residual_gate_mm", number(&Scenario::calibration_dot_residual_gate_mm, 0.01, 100)},
      {"expect.p95_dev_mm_max", expectNumber(&ScenarioExpect::p95_dev_mm_max)},
      {"expect.mean_dev_mm_max", expectNumber(&ScenarioExpect::mean_dev_mm_max)},
      {"expect.fully_covered_min", expectNumber(&ScenarioExpect::fully_covered_min)},
      {"expect.fully_covered_max", expectNumber(&ScenarioExpect::fully_covered_max)},
      {"expect.marked_min", expectNumber(&ScenarioExpect::marked_min)},
      {"expect.fallback_min", expectNumber(&ScenarioExpect::fallback_min)},
      {"expect.detected_min", expectNumber(&ScenarioExpect::detected_min)},
      {"expect.descriptor_matched_min", expectNumber(&ScenarioExpect::descriptor_matched_min)},
      {"expect.unmarked_max", expectCount(&ScenarioExpect::unmarked_max)},
      {"expect.false_detections_max", expectCount(&ScenarioExpect::false_detections_max)},
      {"expect.alarms_max", expectCount(&ScenarioExpect::alarms_max)},
  };
  return f;
}

Scenario build(Leaves leaves, const std::string& origin, const std::vector<std::string>& overrides) {
  for (const std::string& o : overrides) {
    const auto eq = o.find('=');
    if (eq == std::string::npos || eq == 0) throw ConfigError("--set " + o + ": expected key.path=value");
    const std::string key = o.substr(0, eq);
    YAML::Node v;
    try {
      v = YAML::Load(o.substr(eq + 1));
    } catch (const YAML::Exception& e) {
      throw ConfigError("--set " + o + ": not a YAML value: " + e.msg);
    }
    leaves[key] = Leaf{v, "--set"};
  }
  Scenario s;
  s.origin = origin;
  s.name = std::filesystem::path(origin).stem().string();
  for (const auto& [key, leaf] : leaves) {
    const auto it = schema().find(key);
    if (it == schema().end()) throw ConfigError(where(leaf, key) + ": unknown key");
    it->second.set(s, leaf, key);
  }
  // Cross-field checks, named.
  if (s.flaw_max_length_mm < s.flaw_min_length_mm) throw ConfigError(origin + ": flaws.max_length_mm < flaws.min_length_mm");
  if (s.flaw_max_width_mm < s.flaw_min_width_mm) throw ConfigError(origin + ": flaws.max_width_mm < flaws.min_width_mm");
  if (s.flaw_max_contrast < s.flaw_min_contrast) throw ConfigError(origin + ": flaws.max_contrast < flaws.min_contrast");
  if (s.descriptor_search_half_along_mm > 0.0 && s.descriptor_search_half_along_mm < 0.5)
    throw ConfigError(origin + ": descriptor.search_half_along_mm must be 0 (the same as search_half_mm) or from 0.5 to 50");
  if (s.refresh_min_s >= s.refresh_lead_s) throw ConfigError(origin + ": refresh.min_s must be < refresh.lead_s");
  if (s.flaw_max_length_mm > s.billet_length_m * 1e3 - s.flaw_head_margin_mm - s.flaw_tail_margin_mm - 300) {
    std::ostringstream m;
    m << origin << ": flaws.max_length_mm (" << s.flaw_max_length_mm << ") does not fit on a " << s.billet_length_m
      << " m billet between flaws.head_margin_mm (" << s.flaw_head_margin_mm << ") and flaws.tail_margin_mm ("
      << s.flaw_tail_margin_mm << ") with 300 mm to spare";
    throw ConfigError(m.str());
  }
  return s;
}

}  // namespace

Scenario loadScenario(const std::string& path, const std::vector<std::string>& overrides) {
  return build(resolve(readFile(path), path, 0), path, overrides);
}

Scenario parseScenario(const std::string& yaml, const std::string& origin,
                       const std::vector<std::string>& overrides) {
  return build(resolve(yaml, origin, 0), origin, overrides);
}

std::vector<NumericKey> numericKeys() {
  std::vector<NumericKey> out;
  for (const auto& [key, field] : schema()) {
    if (!field.range) continue;
    NumericKey k = *field.range;
    k.key = key;
    out.push_back(k);
  }
  return out;
}

}  // namespace billetmark::scenarios

#pragma once
// Scenario files: the line, the billets and their flaws, the perturbations f(v), the sensors,
// the calibration procedure, the relocalization mode, trials, seed, and `expect:` bounds that
// make a run pass or fail. `base:` inherits another file (relative to this one); `--set
// key.path=value` overrides any key. Unknown keys, wrong types and out-of-range values are an
// error naming the file, line and key path. Units are in the key names.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace billetmark::scenarios {

struct ScenarioExpect {
  std::optional<double> p95_dev_mm_max;    ///< per-flaw mean |d|, 95th percentile, at most
  std::optional<double> mean_dev_mm_max;   ///< mean over flaws of the per-flaw mean |d|, at most
  std::optional<double> fully_covered_min; ///< share of flaws fully covered, at least
  std::optional<double> fully_covered_max; ///< ... at most (for the `none` baseline)
  std::optional<double> marked_min;        ///< share marked or marked_fallback, at least
  std::optional<double> fallback_min;      ///< share marked_fallback, at least (a fallback scenario's)
  std::optional<int> unmarked_max;         ///< unmarked flaws, at most
  std::optional<double> detected_min;      ///< share of true flaws the 2D detection reported
  std::optional<int> false_detections_max; ///< reported flaws that match no true one, at most
  std::optional<int> alarms_max;           ///< the run's alarms (report.json's `alarms`), at most
  /// Share of the flaws that reached Eq. 6 whose descriptor matched (Eq. 3: branch `descriptor`
  /// or `projection_disagree`), at least.
  std::optional<double> descriptor_matched_min;
};

struct Scenario {
  std::string name;
  std::string origin;                 ///< file it came from
  std::uint64_t seed = 1;
  int trials = 1;
  std::string mode = "fused";         ///< none, projection, descriptor, fused, line
  std::string latency = "measured";   ///< measured, zero, fixed_ms
  double fixed_latency_ms = 800.0;
  double latency_quantum_ms = 250.0;  ///< measured latency rounded up to this (determinism)

  // line
  double speed_m_s = 0.2;
  double chalk_offset_m = 1.8;
  // billets
  double billet_length_m = 14.0;
  int billets = 1;
  double gap_m = 0.5;
  double bow_mm = 0.0;
  double twist_deg_per_m = 0.0;
  double corner_radius_mm = 4.0;
  double billet_width_mm = 140.0;
  // flaws (random)
  int flaws_per_billet = 1;
  std::string faces = "random";       ///< random, A, B, pairs (one on each face, same position)
  double flaw_min_length_mm = 50.0, flaw_max_length_mm = 500.0;
  double flaw_min_width_mm = 0.5, flaw_max_width_mm = 2.0;
  double flaw_min_contrast = 0.3, flaw_max_contrast = 0.8;  ///< 1 = the MT camera's nominal flaw
  double flaw_head_margin_mm = 300.0;   ///< no random flaw starts nearer the head
  double flaw_tail_margin_mm = 1900.0;  ///< ... nor ends nearer the tail
  bool flaws_at_ends = false;  ///< each billet's first flaw starts at the head margin, its second
                               ///< ends at the tail margin (the others random between; with
                               ///< faces: pairs, its first and second pairs)
  // perturbations f(v)
  double roller_height_sigma_mm = 0.0;
  double roller_lateral_sigma_mm = 0.0;
  double roller_eccentricity_sigma_mm = 0.0;
  double groove_asymmetry_sigma_deg = 0.0;
  /// One roller table for the calibration and every trial (its tolerances drawn from `seed`);
  /// false: a new roller table for every trial and for the calibration.
  bool fixed_installation = false;
  std::vector<double> push_force_sigma_n{0, 0, 0};
  std::vector<double> push_torque_sigma_nm{0, 0, 0};
  /// Every perturbation above (the rollers' tolerances and the pushes) times this: one knob for
  /// a sweep over the line's level of f(v) (1 = as given, 0 = a perfect line).
  double perturbation_scale = 1.0;
  // sensors
  double trigger_every_mm = 100.0;
  bool trigger_from_head = true;    ///< the 2D trigger restarts, with a frame, at each billet's head
  bool e1_at_detection_eye = true;  ///< E1's wheel at the detection photo-eye (hal::SimLineConfig)
  bool latch_eyes = true;  ///< E1 and E2 latch their count at their eyes' edges (hal::SimLineConfig)
  double acquisition_ms = 700.0;
  /// The 3D frame shows the line this long after its trigger (hal::SimLineConfig).
  double camera3d_exposure_delay_ms = 0.0;
  bool camera3d_stamps_exposure = true;  ///< ... and stamps the frame with it (else the trigger's time)
  double camera3d_fail_probability = 0.0;
  double camera2d_drop_probability = 0.0;
  bool chalk_sensor = true;           ///< the chalk holder's travel sensor is fitted
  double chalk_sensor_fail_probability = 0.0;  ///< share of its readings that time out
  double depth_noise_mm = 0.1;
  /// The measuring wheels of E1 and E2 (the twin's sim::EncoderConfig): the mean share of the
  /// billet's travel each does not roll (a wet or worn wheel; its counts per mm stay the calibrated
  /// ones), the slip's standard deviation about it, and how far along the travel it stays alike.
  double e1_slip_fraction = 0.0, e1_slip_sigma = 0.0;
  double e2_slip_fraction = 0.0, e2_slip_sigma = 0.0;
  double encoder_slip_correlation_m = 0.5;
  double intensity_gain = 1.6;        ///< the 3D camera's own light (lighting change)
  double mt_gain_db = 0.0;            ///< the 2D cameras' gain
  double detection_max_width_mm = 6.0;  ///< 2D indications wider than this are not flaws
  bool track_face_edges = true;       ///< x_2d from the face's centre as seen (corner glow)
  double edge_search_mm = 25.0;       ///< the corners' glow looked for this far around where calibrated
  double edge_step_tolerance_mm = 0.5;  ///< a glow pair of the edges' width far from them is a step
  double edge_step_balance = 0.5;     ///< ... as is one that moved both edges one way, by about as much
  double edge_pair_tolerance_mm = 3.0;  ///< the two corners' glow one face width apart within this
  double edge_peak_ratio = 1.3;       ///< a corner's glow this many times the level around it
  double edge_single_band_near_mm = 2.0;  ///< one edge in view: the face's side looked at from here ...
  double edge_single_band_far_mm = 5.0;   ///< ... to here from the edge, either side
  double edge_single_face_ratio = 1.5;    ///< the face's side this many times brighter than the other
  bool x2d_perspective = true;        ///< x_2d through the section's pose from both faces' glow
  bool pose_refresh = false;          ///< a second 3D frame before the chalk (beyond the paper)
  /// The billet tracked past the 3D camera in E1's units, by E1's travel per metre of E2's
  /// measured while both wheels roll on it (beyond the paper; line::ControllerConfig::
  /// e1_scale_from_e2), from this much common travel on, and refused beyond this deviation from 1.
  bool e1_scale_from_e2 = false;
  double e1_scale_min_travel_m = 0.5;
  double e1_scale_max_deviation = 0.05;
  // the SIFT-like descriptor (Eqs. 2-3) and Eq. 6 (pipeline/descriptor.hpp, fusion.hpp)
  double descriptor_h1 = 0.5;         ///< Eq. 3: a match needs the distance of unit descriptors <= h1
  int descriptor_grid = 4;            ///< subdivisions per side (n = grid^2)
  int descriptor_harmonic_m = 2;      ///< m of Eq. 2
  double descriptor_cell_mm = 3.0;    ///< side of one subdivision on the face
  double descriptor_smooth_mm = 0.5;  ///< Gaussian sigma before gradients (0: off)
  double descriptor_search_half_mm = 8.0;  ///< search window half-size, across (and along, by default)
  double descriptor_search_half_along_mm = 0.0;  ///< along the billet, if not 0 (0: search_half_mm)
  double descriptor_mask_half_width_mm = 7.0;  ///< the flaw's own band left out of D (0: off)
  int descriptor_refine_grid = 8;     ///< the finer D that refines the match's position (0: off)
  double descriptor_refine_half_mm = 1.2;  ///< the refinement's search half-size around the match
  double fusion_h2_mm = 1.0;          ///< Eq. 6: P_sif is taken when within this of P_proj
  bool fusion_along_from_descriptor = false;  ///< Eq. 6 across the billet only; P_sif's place along taken
  // a billet's ends at the detection station (line::ControllerConfig)
  double tail_frames_grace_ms = 200.0;  ///< after the tail, frames still on their way have this long
  double coverage_tolerance_mm = 3.0;   ///< a longer stretch at an end in no frame is a frame problem
  double e1_standstill_ms = 50.0;       ///< E1 still this long before the tail: its wheel left first
  // marking (the controller's chalk; a site tunes these to its manipulator and pen)
  double overdraw_mm = 5.0;           ///< the chalk starts this early and ends this late
  double pen_lead_ms = -1.0;   ///< pen down commanded this long before the chalk is to touch; < 0: the twin pen's
                               ///< time to the surface (its stroke less the press depth)
  double lift_lead_ms = -1.0;  ///< the pen's time to take up the press depth after pen up (the lift is led by it,
                               ///< scaled by the holder's compression); < 0: the twin pen's
  double move_speed_m_s = 0.4;        ///< manipulator speed for moves to a flaw
  double chalk_width_mm = 8.0;        ///< width of the line the twin's chalk leaves (the audit's)
  double press_depth_mm = 4.0;        ///< target this far into the surface (the holder takes it up)
  double chalk_contact_min_mm = 0.1;  ///< the holder pushed in this far: the chalk is on the surface
  double chalk_min_contact_fraction = 0.8;  ///< a stroke on the surface less than this is unmarked
  double max_late_start_mm = 50.0;    ///< a flaw whose start is further past the chalk is left unmarked
  double fallback_margin_mm = 50.0;   ///< no 3D result this far before the pen must go down: the static target
  bool preposition = true;            ///< hover over the next flaw's static target while it is relocalized
  double stroke_gap_mm = 50.0;        ///< strokes closer than this along share the chalk (the later is unmarked)
  double acquisition_timeout_ms = 3000.0;  ///< a 3D acquisition that takes longer is a failure
  double latch_retry_s = 30.0;  ///< an encoder's latch that did not answer is not read again for this long
  /// A start that passed the 3D camera's plane while the camera was busy is captured late up to
  /// this far past it; further, the flaw is marked from the static calibration.
  double busy_camera_max_mm = 50.0;
  int line_frames = 3;                ///< mode line: 3D frames along the flaw
  /// How x_2d is scaled onto the 3D face: nominal (from the ridge at the face width) or
  /// measured (the paper's Eq. 4 between the edges the 3D camera found); pipeline/projection.hpp.
  std::string projection_scale = "nominal";
  // pose refresh (line.pose_refresh)
  double refresh_lead_s = 2.5;        ///< the refresh frame is taken this long before the press
  double refresh_min_s = 1.3;         ///< ... and not later than this
  double refresh_guard_s = 1.0;       ///< no refresh frame when a flaw reaches the 3D camera sooner
  double refresh_max_shift_mm = 10.0; ///< a larger measured motion is a wrong fit, not used
  double refresh_crop_half_mm = 150.0;  ///< the billet's frame is fitted over +-this along y_3d
  bool refresh_twist = true;          ///< the sections' turn (twist) measured and taken into the refresh
  bool refresh_track = false;         ///< refresh frames until the stroke ends, each one moving the chalk
  double refresh_twist_inlier_mm = 1.0;  ///< points this near a face's plane measure the turn
  int refresh_twist_min_points = 2000;   ///< per half-face, or the turn is not measured
  double refresh_quantum_ms = 100.0;     ///< the refresh fit's measured latency rounded up to this
  int refresh_pixel_step = 2;            ///< the refresh fits every this-th pixel and row
  // calibration (Section 6.1 in the twin)
  int calibration_points = 8;
  double picking_error_mm = 0.0;
  /// The static 2D calibration's marks read off the MT images by hand: Gaussian on each x_2d, mm.
  double static_picking_error_mm = 0.0;
  /// The calibration billet is carried into each of its places by the rollers from this far
  /// upstream and stopped there, as the line would bring it (0: set down at rest in place; over
  /// six seeds of the nominal line the two were as far from the truth, 0.32 and 0.34 mm).
  double calibration_approach_m = 0.0;
  double calibration_approach_speed_m_s = 0.2;  ///< ... at the line's speed, but at most this
  /// The calibration billet rests at this many places, each this much further downstream (its
  /// dots always under the chalk, so further back on the billet), and one fit takes the pairs of
  /// all: a single resting pose sets the transfer by up to millimetres.
  int calibration_placements = 8;
  double calibration_placement_spacing_m = 1.75;
  /// Finding the dots (app::CalibrationProcedure): the brightness increase that makes a dot, the
  /// depth window's half size and its two outlier gates.
  int calibration_dot_min_increase = 20;
  int calibration_dot_window_half_px = 4;
  double calibration_dot_depth_gate_mm = 3.0;
  double calibration_dot_residual_gate_mm = 0.5;

  ScenarioExpect expect;
};

/// A numeric scenario key and the range its files and --set accept.
struct NumericKey {
  std::string key;
  double lo = 0.0, hi = 0.0;
  bool integer = false;
};

/// Every numeric key of the schema (number or integer; expect.* bounds are not ranged), by name.
std::vector<NumericKey> numericKeys();

/// Loads a scenario, applying `overrides` ("key.path=value", YAML scalars) after `base:`.
Scenario loadScenario(const std::string& path, const std::vector<std::string>& overrides = {});
Scenario parseScenario(const std::string& yaml, const std::string& origin,
                       const std::vector<std::string>& overrides = {});

}  // namespace billetmark::scenarios

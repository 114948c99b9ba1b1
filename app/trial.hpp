#pragma once
// One trial of the line in the twin, and the calibration procedures of Section 6.1 run in the
// twin (the chalk dots found automatically in the 3D camera's data, not picked by hand).

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "hal/registry.hpp"
#include "hal/sim_line.hpp"
#include "line/controller.hpp"
#include "line/metrics.hpp"

namespace billetmark::app {

struct TrialSpec {
  hal::SimLineConfig line;                  ///< twin and sensors
  hal::SiteConfig site;                     ///< backend of each device (all `sim` by default)
  line::ControllerConfig controller;        ///< mode, pipeline parameters (calibration set here)
  sim::BilletGeometry billet;
  int billets = 1;                          ///< back to back, gap_m apart
  double gap_m = 0.5;
  std::vector<sim::FlawLine> flaws;         ///< explicit flaws (on every billet), or:
  int random_flaws = 1;                     ///< this many random flaws per billet when none given
  int face_mode = 0;                        ///< random flaws: 0 = random faces, 1 = all A, 2 = all B,
                                            ///< 3 = pairs, one on each face at nearly the same start
  double flaw_min_length_m = 0.05, flaw_max_length_m = 0.5;
  double flaw_min_width_m = 0.0005, flaw_max_width_m = 0.002;
  double flaw_min_contrast = 0.3, flaw_max_contrast = 0.8;
  double flaw_head_margin_m = 0.3;  ///< no random flaw starts nearer the head, m
  double flaw_tail_margin_m = 1.9;  ///< ... nor ends nearer the tail, m
  bool flaws_at_ends = false;       ///< the first random flaw at the head margin, the second at the tail's
  double head_start_y_m = -0.3;             ///< where the first head starts, m
  std::string scene_vtm;                    ///< when set: the VTK scene at the trial's end
                                            ///< (billets, flaws, chalk traces, rollers, cameras)
  std::string record_dir;                   ///< when set: every device call recorded there
                                            ///< (hal/session.hpp), for `billetmark replay`
  /// When set: called from the trial's thread about once a simulated second with the share of
  /// its nominal time run (0..1; a billet slowed by the perturbations may take longer), for a
  /// progress bar over a long trial (a train of billets).
  std::function<void(double)> on_progress;
  std::string validate() const;
};

struct CalibrationOutcome {
  std::string error;                        ///< empty on success
  pipeline::RigidTransform cam3d_to_manip;
  double rms_mm = 0.0;
  int points = 0;                           ///< pairs found, over every placement
  int placements = 0;                       ///< where the calibration billet rested
  int flagged = 0;                          ///< outliers the leave-one-out rule dropped
  line::StaticFaceCalibration static_a, static_b;
  bool static_calibrated = true;            ///< false: no static 2D calibration (a plant line)
  double static_rms_a_mm = 0.0, static_rms_b_mm = 0.0;  ///< the static lines' fit, per face
  /// What the procedure measured, as `billetmark calibrate` reads it (--pairs, --mt-pairs): the
  /// 3D pairs of every placement (before outliers are dropped), and each face's (x_2d, p_M).
  std::vector<pipeline::PointPair> pairs;
  std::vector<pipeline::StaticPair> mt_pairs;
  double angle_to_truth_deg = 0.0;          ///< audit only: against the twin's true geometry
  double translation_to_truth_mm = 0.0;
};

/// How Section 6.1 is run in the twin (scenario keys `calibration.*`).
struct CalibrationProcedure {
  int points = 8;                ///< chalk dots at each placement
  double picking_error_m = 0.0;  ///< a person picking the dots by hand: Gaussian per axis, m
  /// The static 2D calibration's marks read off the MT images by hand: Gaussian on x_2d, m.
  double static_picking_error_m = 0.0;
  /// The calibration billet is set down (or carried in) at this many places along the line, each
  /// `placement_spacing_m` further downstream, with its dots always under the chalk and the 3D
  /// camera (so further back on the billet at each), and one SVD fit takes the pairs of all. A
  /// resting billet sits as the rollers under it put it, and that pose differs between the
  /// chalk and the camera by up to millimetres; a running billet's flaws pass there from every
  /// part of the billet and at every phase of the roller pitch. The default 8 x 1.75 m puts the
  /// dots from 1 to 13.25 m behind the head, at 8 phases of the 2 m pitch.
  int placements = 8;
  double placement_spacing_m = 1.75;
  /// > 0: the billet is carried into each place by the rollers from this far upstream, at the
  /// line's speed but at most approach_speed_m_s, and stopped there; 0: set down at rest.
  double approach_m = 0.0;
  double approach_speed_m_s = 0.2;
  /// Finding the dots: a dot is what became at least this much brighter (8-bit counts) when it
  /// was drawn, its 3D point the plane through the depth of a window of +-this many pixels
  /// around it, after points farther than the depth gate from the window's median depth and then
  /// those off the first plane by more than max(residual gate, 3 x its RMS) are dropped.
  int dot_min_increase = 20;
  int dot_window_half_px = 4;
  double dot_depth_gate_m = 0.003;
  double dot_residual_gate_m = 0.0005;
  std::string validate() const;  ///< empty when valid
};

/// Section 6.1 in the twin: at each placement the manipulator chalks `points` dots on a resting
/// billet at the chalk station, the billet is moved back by the chalk offset under the 3D camera,
/// the dots are found in its intensity and depth, and the SVD fit (Eqs. 7-10) over all pairs
/// solves R, t. The static calibration of the 2D cameras for mode `none`: the first placement's
/// dots on each face seen by its MT camera at the detection station. The cleaning section's
/// pushes are off: the line is stopped for the procedure.
CalibrationOutcome calibrateInTwin(const hal::SimLineConfig& line, double chalk_offset_m,
                                   std::uint64_t seed, const CalibrationProcedure& procedure = {});

/// Where a marked flaw's signed offset (chalk minus flaw across its face) came from, by the
/// twin's truth: each term is how far the chalk's landing point across the face moved at that
/// step, mm. Evaluated along the flaw on the billet's faces as they are (bow and twist
/// included), where the tool's axis through the target meets them.
///  - relocalization: the relocalized point against the flaw (true camera pose, billet as at
///    the capture, moved by the chalk offset);
///  - calibration: the target by the calibration found against that point put through the twin's
///    true camera and manipulator poses;
///  - transport: the billet as it passes under the chalk against the billet as at the capture
///    moved by the chalk offset (roll, lateral, height and yaw picked up on the way);
///  - refresh: the pose refresh's correction of the target (0 without it);
///  - after_refresh: with a refresh, the billet's motion after its frame (transport is then the
///    motion until it);
///  - chalk: the rest (repeatability, the holder, the trace's sampling).
struct DeviationBudget {
  double relocalization_mm = 0.0, calibration_mm = 0.0, transport_mm = 0.0, refresh_mm = 0.0, chalk_mm = 0.0;
  /// With a pose refresh, transport_mm is the billet's motion until the refresh frame and this
  /// the motion after it (0 without a refresh); the terms still add up to the deviation.
  double after_refresh_mm = 0.0;
  /// The billet's ridge at the flaw's start, at the capture, against the nominal pose:
  /// across the line (+X), height (+Z) in mm and the roll about +Y of the flaw's section (its
  /// face's normal; on a twisted billet not the head's) in degrees.
  double capture_lateral_mm = 0.0, capture_height_mm = 0.0, capture_roll_deg = 0.0;
};

struct FlawResult {
  int billet = 0;
  sim::FlawLine truth;
  std::optional<line::FlawRecord> record;   ///< what the controller did (none: not detected)
  /// Not detected: the candidate line at its place the 2D detector rejected, if there was one
  /// (the longest, when the line came in pieces), and how many pieces there were.
  std::optional<pipeline::RejectedLine> rejected_as;
  int rejected_pieces = 0;
  line::FlawDeviation deviation;
  std::string outcome;                      ///< marked, marked_fallback, unmarked
  std::string reason;
  int chalk_points = 0;                     ///< contact points of its strokes on the billet
  int chalk_missed_steps = 0;               ///< pen down but no surface within reach
  int chalk_bottomed_steps = 0;             ///< holder compressed beyond its travel
  /// Marked from a relocalized point with one target (not mode line, not a fallback), in the twin.
  std::optional<DeviationBudget> budget;
};

/// One pen-down episode as the twin recorded it (the audit trail of the chalk).
struct StrokeSummary {
  int billet = -1;
  double start_s = 0, end_s = 0;
  int points = 0, touching_steps = 0, missed_steps = 0, bottomed_out_steps = 0;
};

struct TrialResult {
  std::string error;
  std::vector<StrokeSummary> strokes;
  std::vector<FlawResult> flaws;
  std::vector<line::FlawRecord> false_detections;  ///< reported flaws that match no true one
  std::vector<line::RejectedCandidate> rejected;   ///< every candidate the 2D detectors rejected
  std::vector<std::string> alarms;
  double sim_time_s = 0.0;
  double wall_s = 0.0;
  double render_s = 0.0;
  double peak_rss_mb = 0.0;
  line::SampleLog samples;                ///< the sample frames the controller wrote
  std::vector<line::FlawRecord> records;  ///< every flaw the controller reported, in its order
  /// Recording: where the run ended (RecordedEnd).
  double record_t_end_s = 0.0;
  long record_done_event = -1;
};

/// The line a trial runs on: spec.line with rollers for its whole train of billets.
hal::SimLineConfig trialLineConfig(const TrialSpec& spec);
TrialResult runTrial(const TrialSpec& spec, const CalibrationOutcome& calibration, std::uint64_t seed);
/// The flaws of each of a trial's billets: spec.flaws on every one (ids numbered on), or
/// spec.random_flaws drawn from `seed` (faces, lengths, places, widths, contrasts), never within
/// the clearance of another on the billet; with flaws_at_ends, the first (pair) at the head margin
/// and the second at the tail margin. A billet that cannot take them all gets an alarm.
std::vector<std::vector<sim::FlawLine>> trialFlaws(const TrialSpec& spec, std::uint64_t seed,
                                                   std::vector<std::string>& alarms);

/// The controller's settings for a trial: the spec's, with the calibration and the 2D cameras'
/// geometry on the billet's faces.
line::ControllerConfig trialControllerConfig(const TrialSpec& spec, const CalibrationOutcome& calibration);

/// A recorded session (TrialSpec::record_dir) played back to the controller.
struct ReplayResult {
  std::string error;                      ///< the session could not be read or the devices not started
  std::vector<line::FlawRecord> records;  ///< every flaw the controller reported, in its order
  std::vector<std::string> alarms;
  long calls_replayed = 0, calls_diverged = 0;
  std::vector<std::string> divergences;   ///< the first ones, in full
  std::vector<std::string> unreplayed;    ///< recorded calls never asked for, per device
  double start_s = 0.0, end_s = 0.0;      ///< the recording's clock
  double wall_s = 0.0;
};

/// Where a recorded run ended: the end time it was given, and the clock event at which its
/// harness stopped it (-1: it ran to the end time).
struct RecordedEnd {
  double t_end_s = 0.0;
  long done_event = -1;
};

/// Runs the controller of `spec` (with `calibration`) on the replay devices of session `dir`,
/// stopped where the recording was.
ReplayResult replayTrial(const TrialSpec& spec, const CalibrationOutcome& calibration, const std::string& dir,
                         const RecordedEnd& end);

}  // namespace billetmark::app

namespace billetmark::scenarios {
struct Scenario;
}

namespace billetmark::app {

/// The trial a scenario file describes (the twin, its sensors and the controller's settings).
TrialSpec scenarioTrialSpec(const scenarios::Scenario& scenario);
/// The scenario's `calibration.*` keys.
CalibrationProcedure scenarioCalibration(const scenarios::Scenario& scenario);

}  // namespace billetmark::app

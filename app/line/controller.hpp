#pragma once
// The line controller: the event loop of Section 4 on the line's Clock, through HAL devices only
// (it cannot tell the twin from the plant).
//
//   2D frames as triggered -> detection per face (pipeline::FlawDetector) -> tracking by encoder
//   -> 3D capture when a flaw's start reaches y_3d = 0 -> relocalization on a worker thread
//   (face extraction, Eq. 5, Eqs. 2-3, Eq. 6) -> manipulator: over the flaw, press when the start
//   reaches the chalk, lift after the flaw's length (Section 4.3).
//
// Every flaw the detector reports ends as marked, marked_fallback (and which method) or unmarked
// with the reason; none disappears.

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "hal/devices.hpp"
#include "pipeline/calibration.hpp"
#include "pipeline/descriptor.hpp"
#include "pipeline/detection.hpp"
#include "pipeline/face_extraction.hpp"
#include "pipeline/fusion.hpp"
#include "pipeline/projection.hpp"

namespace billetmark::line {

/// How the flaw is placed for the chalk.
enum class RelocMode {
  kNone,        ///< the paper's initial method: static 2D-camera calibration plus the encoder
  kProjection,  ///< Eq. 5 on the 3D frame
  kDescriptor,  ///< Eqs. 2-3 (projection when it finds no match: a fallback)
  kFused,       ///< Eq. 6, the paper's method (the default)
  kLine,        ///< fused at the start, middle and end: the chalk follows the measured line
};
const char* toString(RelocMode m);
bool parseRelocMode(const std::string& s, RelocMode& out);

/// When a relocalization result may be used: after the CPU time it took (measured),
/// at once (zero), or after a fixed time.
enum class LatencyModel { kMeasured, kZero, kFixed };
const char* toString(LatencyModel m);

/// Mode `none`: each face's x_2d mapped to the chalk's target in M by a static calibration of
/// the 2D cameras against the manipulator, made with the billet at rest in its nominal pose:
/// target = origin + x2d * direction (direction per metre of x_2d).
struct StaticFaceCalibration {
  Eigen::Vector3d origin_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d direction = Eigen::Vector3d::UnitX();
};

struct ControllerConfig {
  RelocMode mode = RelocMode::kFused;
  pipeline::DetectionCameraConfig camera_a, camera_b;  ///< head_count is set per billet
  pipeline::DetectionConfig detection;
  /// x_2d under perspective (beyond the paper's linear mapping): the section's roll and shift at
  /// the detection station from both faces' corner glow in the trigger that saw the flaw's start,
  /// and the flaw's column mapped through it onto the face (pipeline/mt_section.hpp). Needs the
  /// face edges tracked (detection.track_face_edges).
  bool x2d_perspective = true;
  double mt_standoff_m = 0.40;     ///< each 2D camera to its nominal face's centre line, m
  pipeline::FaceExtractionMethod face_method = pipeline::FaceExtractionMethod::kFast;
  pipeline::FaceExtractionConfig face_extraction;
  pipeline::ProjectionConfig projection;
  pipeline::DescriptorConfig descriptor;
  pipeline::FusionConfig fusion;
  pipeline::RigidTransform cam3d_to_manip;           ///< Eq. 7: p_M = R p_C3 + t
  StaticFaceCalibration static_a, static_b;          ///< for mode none (and its fallback)
  /// false: there is no static 2D-camera calibration (a plant line calibrated for the 3D camera
  /// only). Mode none is refused, the manipulator does not hover over static targets, and a flaw
  /// without a 3D result is left unmarked instead of falling back.
  bool static_calibrated = true;
  /// Travel from the 3D camera's plane y_3d = 0 to the chalk, m (DESIGN: 1.8 m). The
  /// calibration was made with the billet moved by this between marking and capture, so a point
  /// captured at y_3d = 0 maps to where the chalk meets it.
  double chalk_offset_m = 1.8;
  double camera3d_offset_m = 0.0;  ///< y_3d = 0 lies this far downstream of the 3D photo-eye, m
  double detection_offset_m = 0.0; ///< 2D row 0 lies this far downstream of the detection eye, m
  /// Once the detection eye has seen a billet's tail, the 2D frames still on their way (exposed
  /// before it, not yet delivered) have this long to arrive; then the billet's detection ends,
  /// its open lines are completed, and any stretch of it in no frame is said, s.
  double tail_frames_grace_s = 0.2;
  /// A stretch at either end of a billet longer than this that no 2D frame showed is a frame
  /// problem (a flaw there cannot have been seen), mm.
  double coverage_tolerance_mm = 3.0;
  /// E1 not counting for longer than this while the detection eye still sees the billet, at its
  /// tail, and the billet moving on by more than two of E1's counts meanwhile (at the speed E1
  /// measured over it: a creeping line's count changes less often): the wheel has left the
  /// billet before the eye, s.
  double e1_standstill_s = 0.05;
  double acquisition_timeout_s = 3.0;  ///< a 3D acquisition that takes longer is a failure
  /// A flaw whose start passed the 3D camera's plane while the camera was busy (acquiring for
  /// another flaw) is captured late, up to this far past the plane; further past it is marked
  /// from the static calibration, m.
  double busy_capture_max_m = 0.05;
  /// An encoder's latch (Encoder::latch) that did not answer is not read again for this long,
  /// s: each read that times out holds the controller's tick.
  double latch_retry_s = 30.0;
  /// Beyond the paper (opt-in): while both measuring wheels roll on one billet (its head past
  /// E2, its tail not yet past E1), E1's travel per metre of E2's is measured over their common
  /// stretch, and the billet is tracked past the 3D camera and the chalk in E1's units by it:
  /// a wheel that slips (E1's, at the wet MT station, say) moves the flaws' positions on the
  /// billet, reported by E1, by its slip times the flaw's distance from the head; tracked so,
  /// what is left is E2's own slip times the chalk's distance from E2's eye. A billet shorter
  /// than the eyes' distance plus e1_scale_min_travel_m has no such stretch and is not rescaled.
  bool e1_scale_from_e2 = false;
  double e1_scale_min_travel_m = 0.5;    ///< the common stretch is used from this long on, m
  double e1_scale_max_deviation = 0.05;  ///< a scale further from 1 is a fault, said, and not used
  double overdraw_m = 0.005;       ///< the chalk starts this early and ends this late, m
  double pen_lead_s = 0.13;   ///< pen down is commanded this long before the chalk is to touch (the start less
                              ///< the overdraw reaching the chalk), s: the pen's time from hover to the surface
  double lift_lead_s = 0.02;  ///< the pen's time to take up the press depth after pen up, s: the lift is
                              ///< commanded this much ahead of the end plus the overdraw, scaled by the
                              ///< compression the chalk holder last read (not led without a reading)
  double max_late_start_m = 0.05;  ///< a flaw whose start is further past the chalk when the pen
                                   ///< could go down is left unmarked (never chalked from mid-flaw)
  /// A flaw whose relocalized point is not there when its start is this far short of where the
  /// pen must start down is marked from the static calibration (the arm's time to its target), m.
  double fallback_margin_m = 0.05;
  double stroke_gap_m = 0.05;      ///< two strokes on one billet closer than this along (overdraw
                                   ///< included) share the chalk: the later one is left unmarked
  double move_speed_m_s = 0.4;     ///< manipulator speed for moves to a flaw
  bool preposition = true;         ///< hover over the next flaw's static target while it is relocalized
  int line_samples = 3;            ///< mode line: 3D frames along the flaw (start, ..., end)
  double tick_s = 0.005;           ///< longest wait of the event loop, s
  LatencyModel latency = LatencyModel::kMeasured;
  double fixed_latency_s = 0.8;    ///< for LatencyModel::kFixed
  /// kMeasured: the CPU time is rounded up to a multiple of this (and of tick_s) before the
  /// result is usable, so that the timeline, and with it the report, does not change with the
  /// machine's load unless a step's time crosses a quantum. 0: as measured.
  double latency_quantum_s = 0.25;
  /// Beyond the paper (opt-in): shortly before the chalk, a second 3D frame of the billet's
  /// section then under the camera measures how the billet has moved since the flaw was
  /// relocalized (its ridge line and faces: across, height, roll, yaw), and the chalk's target
  /// is moved with it. Skipped when the camera is needed for a flaw arriving, when the section
  /// is off the billet, or when the result would come too late.
  bool pose_refresh = false;
  double refresh_lead_s = 2.5;     ///< the refresh frame is taken this long before the press
  double refresh_min_s = 1.3;      ///< ... and not later than this (acquisition, fit, move)
  double refresh_guard_s = 1.0;    ///< no refresh frame when a flaw reaches the camera sooner
  double refresh_max_shift_m = 0.01;  ///< a larger measured motion is a wrong fit, not used
  double refresh_crop_half_m = 0.15;  ///< the billet's frame is fitted over +-this along y_3d
  /// A twisted billet's sections turn along it, so the section under the 3D camera at the
  /// refresh lies turned against the flaw's, which is then further down the line. The turn rate
  /// is measured in both frames (their near and far halves) and the refreshed frame turned on
  /// to the flaw's section about the billet's axis. Off: the refreshed frame is taken as the
  /// flaw's.
  bool refresh_twist = true;
  /// Tracking (with pose_refresh): refresh frames one after another, from refresh_lead_s before
  /// the press until the stroke ends, each one moving the chalk's target (with the pen down
  /// too, so the chalk follows a billet that rocks under it). Off: one refresh frame per flaw.
  bool refresh_track = false;
  double refresh_twist_inlier_m = 0.001;  ///< points this near a face's plane measure the turn
  int refresh_twist_min_points = 2000;    ///< per half-face, or the turn is not measured
  /// The refresh's frame is fitted on every this-th pixel of every this-th row (the point
  /// counts above, and the face extraction's, are for full frames and scaled down with it).
  int refresh_pixel_step = 2;
  /// kMeasured: a refresh frame's fit is rounded up to a multiple of this instead of
  /// latency_quantum_s. The fit takes about 10 ms (at most about 45 ms seen, two trials at once
  /// on two cores), so 0.1 s keeps twice that as margin; 0.25 s added 0.24 s to every refresh.
  double refresh_latency_quantum_s = 0.1;
  double press_depth_m = 0.004;    ///< the chalk's target lies this far into the surface, m
                                   ///< (the compliant holder takes it up)
  Eigen::Vector3d tool_axis_m = -Eigen::Vector3d::UnitZ();  ///< pressing direction in M
  /// The chalk holder's travel sensor, where the manipulator has one: read at every tick while
  /// the flaw passes under the chalk. A reading pushed in by at least chalk_contact_min_m is the
  /// chalk on the surface; a stroke with fewer of its readings on the surface than
  /// chalk_min_contact_fraction is left unmarked (the chalk did not draw it).
  double chalk_contact_min_m = 0.0001;
  double chalk_min_contact_fraction = 0.8;
  std::string sample_dir;           ///< when set: every sample_every-th 2D frame and every 3D
  int sample_every = 10;            ///< frame are written there as PNG (for people to look at)
  /// The samples take at most about this many bytes on disk, half for the 2D frames and half
  /// for the 3D ones: each kind stops after the frame that passes its half (a 3D frame's depth
  /// and intensity are written together). 0: no limit. A billet's 2D samples (every 10th
  /// frame) take about 13 MB, a flaw's 3D frame 2-3 MB.
  std::uint64_t sample_budget_bytes = 100ull * 1024 * 1024;
  std::string validate() const;
};

/// What the controller wrote to ControllerConfig::sample_dir.
struct SampleLog {
  int written = 0;          ///< files
  std::uint64_t bytes = 0;  ///< their size on disk
  int skipped = 0;          ///< frames not written: the budget was reached, or a write failed
  std::string note;         ///< why frames were skipped, from the first one ("" when none was)
};

enum class Outcome { kMarked, kMarkedFallback, kUnmarked, kPending };
const char* toString(Outcome o);

/// One pipeline step's latency.
struct StepLatency {
  std::string step;
  double ms = 0.0;
};

/// Everything the controller did with one detected flaw.
struct FlawRecord {
  int id = 0;                    ///< unique over the run
  int billet = 0;                ///< order of the billet on the line (0, 1, ...)
  pipeline::DetectedFlaw detection;
  RelocMode mode = RelocMode::kFused;
  std::string method;            ///< what placed the chalk: none, projection, descriptor, fused...
  std::string fusion_branch;     ///< Eq. 6 branch in modes fused and line (empty in the others)
  std::optional<Eigen::Vector3d> p_proj_cam, p_sif_cam, p_cam;  ///< camera frame, m
  std::vector<Eigen::Vector3d> targets_m;  ///< chalk targets in M (line mode: several)
  /// pose_refresh: the billet's motion since the relocalization, moved into the targets (camera
  /// frame, m), or why there was none.
  std::optional<Eigen::Vector3d> refresh_shift_cam;
  std::optional<double> refresh_turn_deg;  ///< the twist turned into the refreshed frame, deg
  std::optional<double> t_refresh_s;       ///< when the (latest) refresh frame was triggered
  int refreshes = 0;                       ///< refresh frames moved into the targets
  /// Every target the manipulator was sent to for this flaw's start, in order: when, where (M),
  /// and the trigger time of the refresh frame it came from (none: the relocalization's).
  struct CommandedTarget {
    double t_s = 0.0;
    Eigen::Vector3d target_m = Eigen::Vector3d::Zero();
    std::optional<double> frame_s;
  };
  std::vector<CommandedTarget> commanded;
  std::string refresh_note;
  /// x2d_perspective: what perspective added to the detector's x_2d (already in detection.x2d_mm),
  /// and the section's roll at the detection station it came from; or why there was none.
  std::optional<double> x2d_perspective_mm;
  std::optional<double> mt_section_roll_deg;
  std::string x2d_note;
  double descriptor_distance = 0.0;
  /// Where the descriptor found the start along the billet, from where the encoders put it
  /// (+ toward the tail), m; nullopt without a match (fusion.along_from_descriptor takes it).
  std::optional<double> sif_along_m;
  /// How far the start had passed the 3D camera's plane y_3d = 0 when its frame was exposed, by
  /// the encoders (+ in the travel direction), m: up to a tick's travel, or up to
  /// busy_capture_max_m when the camera was busy as the start reached the plane, plus the
  /// travel from the trigger to the exposure (the frame's timestamp). P_proj is placed there.
  std::optional<double> start_past_plane_m;
  /// The line's speed by E2 when that frame came, in E1's units, m/s (0: no frame).
  double capture_speed_m_s = 0.0;
  Outcome outcome = Outcome::kPending;
  /// E1's travel per metre of E2's on this flaw's billet when its pen went up (1: not measured or
  /// not used; controller.e1_scale_from_e2), and with that setting on, how it was measured.
  double e1_per_e2 = 1.0;
  std::string e1_scale_note;
  std::string reason;            ///< for fallbacks and unmarked flaws
  bool late = false;             ///< the result came after the deadline
  /// t_capture_s: the first 3D frame's trigger; t_exposure_s: its exposure (the frame's
  /// timestamp, at or after the trigger).
  double t_detected_s = 0.0, t_capture_s = 0.0, t_exposure_s = 0.0, t_result_s = 0.0, t_deadline_s = 0.0;
  double t_press_s = 0.0, t_lift_s = 0.0;
  /// The chalk holder's readings while the flaw passed under the chalk: those read, those with
  /// the chalk on the surface, those bottomed out, those the manipulator failed to give; and
  /// why there were none (no sensor) or what went wrong.
  int chalk_readings = 0, chalk_touching = 0, chalk_bottomed = 0, chalk_read_failures = 0;
  /// The holder's compression over the readings on the surface: sum (for the mean), least, most, m.
  double chalk_compression_sum_m = 0.0, chalk_compression_min_m = 0.0, chalk_compression_max_m = 0.0;
  std::string chalk_note;
  std::vector<StepLatency> latencies;
};

/// Where the descriptor found the flaws' starts against where the encoders put them
/// (FlawRecord::sif_along_m), over every start it matched: a steady offset along is a 3D camera
/// that shows the line later (or earlier) than its frames' timestamps say, by the offset over
/// the line's speed, or encoders that place the starts off along. `billetmark line` on the
/// plant prints it to check the camera's exposure_delay_ms.
struct DescriptorAlong {
  int matches = 0;
  double median_mm = std::numeric_limits<double>::quiet_NaN();
  /// The median over the matches of -sif_along / speed: how much later than its timestamp the
  /// frame showed the line, if the encoders are right, ms.
  double exposure_ms = std::numeric_limits<double>::quiet_NaN();
};
DescriptorAlong descriptorAlong(const std::vector<const FlawRecord*>& records);

/// A candidate line a 2D detector did not report as a flaw, with its billet and face.
struct RejectedCandidate {
  int billet = 0;
  pipeline::Face face = pipeline::Face::kA;
  pipeline::RejectedLine line;
};

/// The devices the controller drives (not owned).
struct LineDevices {
  hal::Clock* clock = nullptr;
  hal::Camera2D* camera_a = nullptr;
  hal::Camera2D* camera_b = nullptr;
  hal::Camera3D* camera3d = nullptr;
  hal::Encoder* e1 = nullptr;    ///< at the detection station
  hal::Encoder* e2 = nullptr;    ///< at the 3D camera
  hal::Manipulator* manipulator = nullptr;
  hal::IoBus* io = nullptr;
};

class LineController {
 public:
  LineController(ControllerConfig config, LineDevices devices);
  ~LineController();
  LineController(const LineController&) = delete;
  LineController& operator=(const LineController&) = delete;

  /// Runs the event loop until the clock reaches t_end_s, then settles what is still pending
  /// (unmarked: "run ended"). Returns "" or why the devices could not be started.
  std::string run(double t_end_s);
  /// The same, ending early at the first tick where `done()` is true (a harness that knows
  /// when the line is empty).
  std::string run(double t_end_s, const std::function<bool()>& done);

  const std::vector<FlawRecord>& flaws() const;
  /// Operator alarms raised (unmarked flaws, device faults), in order.
  const std::vector<std::string>& alarms() const;
  /// Frames the detectors refused, with why.
  const std::vector<std::string>& frameProblems() const;
  /// Every candidate line the 2D detectors rejected so far, by billet, then face A and B.
  std::vector<RejectedCandidate> rejectedCandidates() const;
  /// The sample frames written so far, and any skipped.
  const SampleLog& samples() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace billetmark::line

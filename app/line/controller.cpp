#include "line/controller.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <Eigen/Geometry>
#include <future>
#include <memory>
#include <iomanip>
#include <limits>
#include <sstream>
#include <utility>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>

#include <opencv2/imgcodecs.hpp>

#include "pipeline/mt_section.hpp"
#include "pipeline/point_cloud.hpp"

namespace billetmark::line {
namespace {

/// The calling thread's CPU time, s: what a step costs, whatever else the machine runs at the
/// time (the latency model's "measured"; wall time would change the timeline with the load).
double threadCpuS() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}
double msSince(double t0) { return (threadCpuS() - t0) * 1e3; }

/// The billet's frame at the camera's plane y_3d = 0: origin on the ridge, y along the ridge
/// toward the head, z between the two faces' normals.
struct BilletFrame {
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d axis_point = Eigen::Vector3d::Zero();  ///< the billet's centre axis at y_3d = 0
  std::optional<double> turn_rad_per_m;  ///< the sections' turn along +R.col(1) (twist), measured
};

std::optional<BilletFrame> billetFrame(const pipeline::FaceExtractionResult& faces) {
  if (!faces.ok()) return std::nullopt;
  const Eigen::Vector3d d = faces.pose.ridge_direction.normalized();
  Eigen::Vector3d up = faces.a.plane.normal.normalized() + faces.b.plane.normal.normalized();
  up -= up.dot(d) * d;
  if (!(up.norm() > 1e-6) || !d.allFinite()) return std::nullopt;
  up.normalize();
  BilletFrame f;
  f.origin = faces.pose.ridge_at_y0;
  f.axis_point = faces.pose.centre_at_y0;
  f.R.col(0) = d.cross(up);
  f.R.col(1) = d;
  f.R.col(2) = up;
  return f;
}

/// The frame's cloud, from every step-th pixel of every step-th row.
pipeline::PointCloud cloudOf(const hal::Frame3D& frame, int step = 1) {
  const pipeline::PinholeIntrinsics k{frame.intrinsics.fx_px, frame.intrinsics.fy_px, frame.intrinsics.cx_px,
                                      frame.intrinsics.cy_px};
  return pipeline::cloudFromZ16(frame.depth, frame.width, frame.height, frame.depth_scale_m, k, step);
}

/// pose_refresh: the billet's frame fitted over a longer band along y_3d than Eqs. 4-5 need,
/// so that the ridge's direction holds over the 1.8 m to the chalk. `cloud` is the 3D frame
/// decimated by cfg.refresh_pixel_step: the face extraction's pixel counts and spans are scaled
/// to it.
std::optional<BilletFrame> refreshFrame(const pipeline::PointCloud& cloud, const ControllerConfig& cfg,
                                        std::string* why = nullptr) {
  const int s = std::max(1, cfg.refresh_pixel_step);
  pipeline::FaceExtractionConfig fc = cfg.face_extraction.decimatedBy(s);
  fc.crop_y_half_m = cfg.refresh_crop_half_m;
  const pipeline::FaceExtractionResult faces = pipeline::makeFaceExtractor(cfg.face_method, fc)->extract(cloud);
  if (!faces.ok() && why) *why = std::string("face extraction: ") + pipeline::toString(faces.status) + ": " + faces.message;
  std::optional<BilletFrame> f = billetFrame(faces);
  if (f && cfg.refresh_twist) {
    const pipeline::SectionTurnRate turn = pipeline::measureSectionTurnRate(
        cloud, faces, cfg.refresh_crop_half_m, cfg.refresh_twist_inlier_m,
        std::max(3, cfg.refresh_twist_min_points / (s * s)));
    if (turn.ok) f->turn_rad_per_m = turn.rad_per_m;
  }
  return f;
}

/// What the worker computes from one 3D frame for one flaw.
struct RelocOutput {
  bool ok = false;
  std::optional<BilletFrame> frame;  ///< pose_refresh: the billet's frame in this 3D frame
  std::string message;
  /// P_proj and P_sif where the frame shows the start: P_proj is Eqs. 4-5's point on y_3d = 0
  /// moved along the billet to where the encoders put the start at the exposure.
  std::optional<Eigen::Vector3d> p_proj, p_sif;
  std::optional<Eigen::Vector3d> along_axis;  ///< the billet's axis toward its tail, camera frame
  /// What takes a point where the frame shows the start to the same point on y_3d = 0, where the
  /// calibration's chalk is reached by the press timing (the encoders): start_past_plane_m along
  /// the axis toward the tail.
  Eigen::Vector3d to_plane = Eigen::Vector3d::Zero();
  pipeline::FusionResult fused;
  double descriptor_distance = 0.0;
  std::vector<StepLatency> latencies;
  double cpu_ms = 0.0;
};

/// start_past_plane_m: how far the flaw's start had passed the plane y_3d = 0 when the frame was
/// exposed (+ in the travel direction), by the encoders. The camera is triggered at the first
/// tick at which the start has reached the plane, so up to a tick's travel past it; further when
/// the camera was still busy then (up to busy_capture_max_m, beyond which the flaw falls back),
/// and by the travel from the trigger to the exposure (the frame's timestamp).
RelocOutput relocalize(const hal::Frame3D& frame, pipeline::Face face, double x2d_m,
                       const std::optional<pipeline::Descriptor>& d2d, bool want_descriptor,
                       double start_past_plane_m, const ControllerConfig& cfg) {
  RelocOutput out;
  const auto t0 = threadCpuS();
  const pipeline::PointCloud cloud = cloudOf(frame);
  out.latencies.push_back({"cloud", msSince(t0)});
  auto t1 = threadCpuS();
  const auto extractor = pipeline::makeFaceExtractor(cfg.face_method, cfg.face_extraction);
  const pipeline::FaceExtractionResult faces = extractor->extract(cloud);
  out.latencies.push_back({"face_extraction", msSince(t1)});
  if (!faces.ok()) {
    out.message = std::string("face extraction: ") + pipeline::toString(faces.status) + ": " +
                  faces.message;
    out.cpu_ms = msSince(t0);
    return out;
  }
  if (cfg.pose_refresh) {
    // The frame's own cloud as it is when the refresh fits every pixel (no copy of it).
    out.frame = cfg.refresh_pixel_step > 1 ? refreshFrame(pipeline::decimated(cloud, cfg.refresh_pixel_step), cfg)
                                           : refreshFrame(cloud, cfg);
  }
  t1 = threadCpuS();
  const pipeline::FaceFit& fit = faces.face(face);
  const pipeline::ProjectionResult proj = pipeline::projectFlawStart(fit, face, x2d_m, cfg.projection);
  out.latencies.push_back({"projection", msSince(t1)});
  if (!proj.ok) {
    out.message = "projection: " + proj.message;
    out.cpu_ms = msSince(t0);
    return out;
  }
  // Face axes on the fitted plane: across from the reference edge toward the other (x_2d grows
  // toward -x_3d), along toward the billet's tail (-y_3d).
  pipeline::FacePlaneView view;
  bool sif_on_edge_along = false;
  {
    const Eigen::Vector3d n = fit.plane.normal;
    Eigen::Vector3d across = cfg.projection.edge(face) == pipeline::ReferenceEdge::kXMax
                                 ? fit.edge_min_at_y0 - fit.edge_max_at_y0
                                 : fit.edge_max_at_y0 - fit.edge_min_at_y0;
    across = (across - across.dot(n) * n).normalized();
    Eigen::Vector3d along = -faces.pose.ridge_direction;
    along = (along - along.dot(n) * n - along.dot(across) * across).normalized();
    view.axis_across = across;
    view.axis_along = along;
    if (along.allFinite()) out.along_axis = along;
  }
  // Eqs. 4-5 give the flaw's line on y_3d = 0. The start lies start_past_plane_m from there along
  // the billet: Eq. 6 compares the descriptor's start with it, and the descriptor's window is
  // centred on it. The arm's target goes back to y_3d = 0 (to_plane).
  if (out.along_axis && std::isfinite(start_past_plane_m)) out.to_plane = start_past_plane_m * *out.along_axis;
  out.p_proj = proj.point_cam_m - out.to_plane;
  view.origin = *out.p_proj;
  if (want_descriptor && d2d) {
    t1 = threadCpuS();
    const pipeline::DescriptorLocation loc =
        pipeline::locateByDescriptor(*d2d, view, frame.intensity, cloud, cfg.descriptor);
    out.latencies.push_back({"descriptor", msSince(t1)});
    out.descriptor_distance = loc.match.distance;
    if (loc.ok) out.p_sif = loc.point_cam_m;
    // A match on the window's edge along may have its true minimum beyond it: its place along
    // is not taken (Eq. 6 as written judges it).
    sif_on_edge_along = loc.ok && loc.match.on_window_edge_along;
  }
  t1 = threadCpuS();
  // Mode line places its path by the frames along the flaw, which have no descriptor: only the
  // start's would move along, so there Eq. 6 stays as written.
  pipeline::FusionConfig fusion = cfg.fusion;
  if (cfg.mode == RelocMode::kLine || sif_on_edge_along) fusion.along_from_descriptor = false;
  out.fused = pipeline::fuse(out.p_proj, out.p_sif, fusion, out.along_axis);
  out.latencies.push_back({"fusion", msSince(t1)});
  // Only modes fused and line take Eq. 6's point.
  if (!out.fused.ok && (cfg.mode == RelocMode::kFused || cfg.mode == RelocMode::kLine)) {
    out.message = "fusion: " + out.fused.message;
    out.cpu_ms = msSince(t0);
    return out;
  }
  out.ok = true;
  out.cpu_ms = msSince(t0);
  return out;
}

/// The billet's frame alone (pose_refresh), with its CPU time.
std::optional<BilletFrame> measureFrame(const hal::Frame3D& frame, const ControllerConfig& cfg, double& cpu_ms,
                                        std::string& why) {
  const auto t0 = threadCpuS();
  const auto f = refreshFrame(cloudOf(frame, cfg.refresh_pixel_step), cfg, &why);
  cpu_ms = msSince(t0);
  return f;
}

enum class Stage { kWaitCapture, kCapturing, kRelocalizing, kComputing, kScheduled, kPressing, kDone };

struct BilletTrack {
  int index = 0;
  std::int64_t e1_head = 0;
  std::optional<std::int64_t> e1_tail;
  std::int64_t e1_head_raw = 0;             ///< E1 as the detection eye saw the head
  double e1_clear_s = 0.0;                  ///< the eye's last reading without it, before the head
  double e1_head_s = 0.0, e1_tail_s = 0.0;  ///< when the detection eye saw the head, the tail
  std::optional<std::int64_t> e2_head;
  /// The tail past encoder E2 (the 3D station's photo-eye fell): E2's count then, when, and the
  /// speed it measured last. From there the billet's travel is the line speed's (a flaw within
  /// line.chalk_offset_m of the tail still has the chalk to reach; E2 rolls on nothing, or on the
  /// next billet, after the gap).
  std::optional<std::int64_t> e2_tail;
  double e2_tail_s = 0.0, e2_tail_speed_m_s = 0.0;
  /// Its head reached the 3D camera's eye while E2 did not answer: it cannot be placed there,
  /// and the next head seen there is the next billet's.
  bool e2_head_lost = false;
  /// controller.e1_scale_from_e2: E1's travel per metre of E2's over the stretch both wheels
  /// rolled on this billet (1 until measured), both counts where that stretch began, and whether
  /// a scale beyond the limit was said.
  double e1_per_e2 = 1.0;
  std::optional<std::int64_t> common_e1_0, common_e2_0;
  std::int64_t common_e1_last = 0;  ///< E1's count at the scale's last update
  double common_m = 0.0;            ///< E2's travel over the stretch the scale was measured on, m
  bool e1_scale_refused = false;    ///< a scale beyond the limit came: 1 from then on, said once
  std::unique_ptr<pipeline::FlawDetector> det_a, det_b;
  bool detection_finished = false;
};

struct Work {
  size_t record = 0;
  Stage stage = Stage::kWaitCapture;
  std::vector<double> capture_along_m;  ///< positions behind the head to capture at
  size_t next_capture = 0;
  std::vector<Eigen::Vector3d> points_cam;  ///< relocalized points (line mode: several)
  std::vector<double> points_along_m;
  double ready_s = 0.0;
  double capture_started_s = 0.0;
  std::optional<RelocOutput> pending;  ///< computed, usable from pending_ready_s
  double pending_ready_s = 0.0;
  std::optional<BilletFrame> frame0;   ///< the billet's frame at the first relocalization
  double frame0_past_m = 0.0;          ///< the head's distance past the 3D camera then (E2)
  double frame0_exposure_s = 0.0;      ///< and when (its exposure)
  double capture_past_m = 0.0;         ///< the same at the trigger of the frame being acquired
  double capture_exposure_s = 0.0;     ///< the exposure of the last frame fetched
  /// pose_refresh: the 3D camera's state for this flaw's refresh frames (kNone: one may be
  /// triggered; kDone: no more), and the frames measured but not yet usable (the latency model).
  enum class Refresh { kNone, kCapturing, kDone } refresh = Refresh::kNone;
  struct PendingRefresh {
    BilletFrame frame;
    double past_m = 0.0;     ///< the head's distance past the 3D camera at its exposure (E2)
    double exposure_s = 0.0;
    double ready_s = 0.0;    ///< usable from
  };
  std::deque<PendingRefresh> refresh_pending;
  int refresh_frames = 0;              ///< refresh frames triggered
  double refresh_trigger_s = 0.0;      ///< the one capturing: when, and the head's distance past
  double refresh_trigger_past_m = 0.0;  ///< the 3D camera then
  std::vector<Eigen::Vector3d> points_cam0;  ///< the relocalized points before any refresh
  std::optional<double> points_frame_s;      ///< the refresh frame points_cam came from
  bool retarget = false;               ///< a refreshed target not yet moved to
  bool fallback_none = false;
  bool pen_down = false;
  double chalk_from_m = 0.0;           ///< along the billet: the chalk's holder is read from here
  double chalk_compression_last_m = 0.0;  ///< the holder's last reading with the chalk on the surface (0: none)
  bool prepositioned = false;          ///< the manipulator was sent over its static target early
};

}  // namespace

const char* toString(RelocMode m) {
  switch (m) {
    case RelocMode::kNone: return "none";
    case RelocMode::kProjection: return "projection";
    case RelocMode::kDescriptor: return "descriptor";
    case RelocMode::kFused: return "fused";
    case RelocMode::kLine: return "line";
  }
  return "?";
}

bool parseRelocMode(const std::string& s, RelocMode& out) {
  for (RelocMode m : {RelocMode::kNone, RelocMode::kProjection, RelocMode::kDescriptor,
                      RelocMode::kFused, RelocMode::kLine}) {
    if (s == toString(m)) {
      out = m;
      return true;
    }
  }
  return false;
}

const char* toString(LatencyModel m) {
  switch (m) {
    case LatencyModel::kMeasured: return "measured";
    case LatencyModel::kZero: return "zero";
    case LatencyModel::kFixed: return "fixed_ms";
  }
  return "?";
}

const char* toString(Outcome o) {
  switch (o) {
    case Outcome::kMarked: return "marked";
    case Outcome::kMarkedFallback: return "marked_fallback";
    case Outcome::kUnmarked: return "unmarked";
    case Outcome::kPending: return "pending";
  }
  return "?";
}

std::string ControllerConfig::validate() const {
  std::ostringstream s;
  const std::string a = camera_a.validate(), b = camera_b.validate(), d = detection.validate();
  if (!a.empty()) s << "camera_a: " << a << "; ";
  if (!b.empty()) s << "camera_b: " << b << "; ";
  if (!d.empty()) s << d << "; ";
  const std::string f = face_extraction.validate(), p = projection.validate();
  if (!f.empty()) s << f << "; ";
  if (!p.empty()) s << p << "; ";
  const std::string ds = descriptor.validate(), fu = fusion.validate();
  // D_2d's and D_3d's configurations are one in a scenario: say a fault in both once.
  if (!ds.empty() && d.find(ds) == std::string::npos) s << ds << "; ";
  if (!fu.empty()) s << fu << "; ";
  if (!(chalk_offset_m > 0.0)) s << "controller.chalk_offset_m must be > 0; ";
  if (!static_calibrated && mode == RelocMode::kNone)
    s << "mode none needs the static 2D camera calibration, and there is none (calibrate --mt-pairs); ";
  if (!(acquisition_timeout_s > 0.0)) s << "controller.acquisition_timeout_s must be > 0; ";
  if (!(busy_capture_max_m >= 0.0)) s << "controller.busy_capture_max_m must be >= 0; ";
  if (!(latch_retry_s >= 0.0 && latch_retry_s <= 3600.0)) s << "controller.latch_retry_s must be in [0, 3600]; ";
  if (!(tail_frames_grace_s >= 0.0 && tail_frames_grace_s <= 10.0))
    s << "controller.tail_frames_grace_s must be in [0, 10]; ";
  if (!(coverage_tolerance_mm >= 0.0)) s << "controller.coverage_tolerance_mm must be >= 0; ";
  if (!(e1_standstill_s > 0.0)) s << "controller.e1_standstill_s must be > 0; ";
  if (!(e1_scale_min_travel_m > 0.0)) s << "controller.e1_scale_min_travel_m must be > 0; ";
  if (!(e1_scale_max_deviation > 0.0 && e1_scale_max_deviation < 0.5))
    s << "controller.e1_scale_max_deviation must be in (0, 0.5); ";
  if (!(overdraw_m >= 0.0)) s << "controller.overdraw_m must be >= 0; ";
  if (!(pen_lead_s >= 0.0)) s << "controller.pen_lead_s must be >= 0; ";
  if (!(lift_lead_s >= 0.0)) s << "controller.lift_lead_s must be >= 0; ";
  if (!(mt_standoff_m * 1e3 > camera_a.face_max_x2d_mm - camera_a.face_min_x2d_mm)) {
    s << "controller.mt_standoff_m must exceed the face's width; ";
  }
  if (!(max_late_start_m >= 0.0)) s << "controller.max_late_start_m must be >= 0; ";
  if (!(fallback_margin_m >= 0.0)) s << "controller.fallback_margin_m must be >= 0; ";
  if (!(stroke_gap_m >= 0.0)) s << "controller.stroke_gap_m must be >= 0; ";
  if (!(move_speed_m_s > 0.0)) s << "controller.move_speed_m_s must be > 0; ";
  if (!(tick_s > 0.0 && tick_s <= 0.1)) s << "controller.tick_s must be in (0, 0.1]; ";
  if (!(line_samples >= 2)) s << "controller.line_samples must be >= 2; ";
  if (!(fixed_latency_s >= 0.0)) s << "controller.fixed_latency_s must be >= 0; ";
  if (!(latency_quantum_s >= 0.0)) s << "controller.latency_quantum_s must be >= 0; ";
  if (!(refresh_lead_s > refresh_min_s && refresh_min_s >= 0.0)) s << "controller.refresh_lead_s must be > controller.refresh_min_s >= 0; ";
  if (!(refresh_guard_s >= 0.0)) s << "controller.refresh_guard_s must be >= 0; ";
  if (!(refresh_max_shift_m > 0.0)) s << "controller.refresh_max_shift_m must be > 0; ";
  if (!(refresh_crop_half_m > 0.0)) s << "controller.refresh_crop_half_m must be > 0; ";
  if (!(refresh_twist_inlier_m > 0.0)) s << "controller.refresh_twist_inlier_m must be > 0; ";
  if (refresh_twist_min_points < 3) s << "controller.refresh_twist_min_points must be >= 3; ";
  if (!(refresh_latency_quantum_s >= 0.0)) s << "controller.refresh_latency_quantum_s must be >= 0; ";
  if (!(refresh_pixel_step >= 1 && refresh_pixel_step <= 8)) s << "controller.refresh_pixel_step must be in [1, 8]; ";
  if (!(press_depth_m >= 0.0)) s << "controller.press_depth_m must be >= 0; ";
  if (!(tool_axis_m.norm() > 0.5)) s << "controller.tool_axis_m must be a direction; ";
  if (!(chalk_contact_min_m >= 0.0)) s << "controller.chalk_contact_min_m must be >= 0; ";
  if (!(chalk_min_contact_fraction >= 0.0 && chalk_min_contact_fraction <= 1.0))
    s << "controller.chalk_min_contact_fraction must be in [0, 1]; ";
  std::string out = s.str();
  if (!out.empty()) out.resize(out.size() - 2);
  return out;
}

struct LineController::Impl {
  ControllerConfig cfg;
  LineDevices dev;
  std::vector<FlawRecord> records;
  std::vector<Work> work;
  std::deque<BilletTrack> billets;
  std::vector<std::string> alarms, frame_problems;
  /// What has been said about a 2D camera's frames (so that a fault is reported once, not at
  /// every poll).
  struct CameraWatch {
    bool failing = false;        ///< the last grab was a fault (not just no frame yet)
    bool said_no_count = false;  ///< a frame came without its latched encoder count
  } watch_a, watch_b;
  bool said_3d_timestamp = false;  ///< a 3D frame's timestamp was not within its acquisition
  bool eye_detection = false, eye_camera3d = false;
  double detection_clear_s = 0.0;  ///< the detection eye's last reading without a billet
  /// Each eye's last reading, at its tick's time (-inf before the first).
  double detection_read_s = -std::numeric_limits<double>::infinity();
  double camera3d_read_s = -std::numeric_limits<double>::infinity();
  /// An encoder's latch of its eye's edges (Encoder::latch): the last edge taken, and whether a
  /// latch that could not be used has been said (once, until one can be again).
  struct LatchWatch {
    std::uint64_t sequence = 0;
    std::string said;            ///< the reason said last (each new one is said once)
    double retry_s = -std::numeric_limits<double>::infinity();  ///< not read before (it failed)
  } latch_e1, latch_e2;
  /// Line speeds no billet line reaches: a latched count further behind the count read than
  /// this speed carries a billet since the eye's last reading is not the edge just seen.
  static constexpr double kLatchMaxSpeedMps = 5.0;
  std::int64_t e1_seen = 0;  ///< E1's count when it last moved while the detection eye saw a billet
  double e1_seen_s = 0.0;    ///< ... and when
  std::optional<std::int64_t> e1_tick;  ///< E1 read this tick while the detection eye saw a billet
  std::optional<std::int64_t> scale_prev_e1, scale_prev_e2;  ///< measureE1Scale's counts of the tick before
  bool a_tail_left_e2 = false;  ///< some billet's tail has left E2 (BilletTrack::e2_tail)
  int next_billet = 0, next_flaw = 1;
  bool camera3d_busy = false;
  size_t camera3d_owner = 0;
  int manipulator_owner = -1;  // work index pressing or scheduled next
  SampleLog sample_log;
  std::uint64_t sample_bytes[2] = {0, 0};   ///< written, of 2D frames [0] and 3D frames [1]
  bool samples_stopped[2] = {false, false};  ///< that kind's half of the budget is used up
  bool sample_write_failed = false;

  /// Writes one sample (the files of one frame, all or none) to cfg.sample_dir. The 2D and the
  /// 3D frames each have half the budget, so that a long train's 2D frames do not leave its 3D
  /// frames out. The first frame of a kind skipped says why in the log's note.
  void writeSample(bool is_3d, const std::vector<std::pair<std::string, const cv::Mat*>>& files) {
    SampleLog& l = sample_log;
    const int k = is_3d ? 1 : 0;
    const char* kind = is_3d ? "3D" : "2D";
    const double half = cfg.sample_budget_bytes / 2.0;
    auto say = [&l](const std::string& m) { l.note += (l.note.empty() ? "" : "; ") + m; };
    if (!samples_stopped[k] && cfg.sample_budget_bytes > 0 && static_cast<double>(sample_bytes[k]) >= half) {
      std::ostringstream n;
      n << "the " << kind << " frames stopped at " << half / (1024.0 * 1024.0) << " MB, half the samples' budget of "
        << cfg.sample_budget_bytes / (1024.0 * 1024.0) << " MB (run --samples-max-mb)";
      say(n.str());
      samples_stopped[k] = true;
    }
    if (samples_stopped[k] || sample_write_failed) {
      ++l.skipped;
      return;
    }
    std::vector<std::string> done;
    std::uint64_t size_sum = 0;
    for (const auto& [name, image] : files) {
      const std::string path = cfg.sample_dir + "/" + name;
      bool ok = false;
      std::string why;
      try {
        ok = cv::imwrite(path, *image);
      } catch (const cv::Exception& e) {
        why = std::string(": ") + e.what();
      }
      std::error_code ec;
      const std::uintmax_t size = ok ? std::filesystem::file_size(path, ec) : 0;
      if (!ok || ec) {
        // None of this frame's files stays (a depth image without its intensity, or a
        // truncated file, is not a sample).
        if (std::filesystem::is_regular_file(path, ec)) std::filesystem::remove(path, ec);
        for (const std::string& d : done) std::filesystem::remove(d, ec);
        say("sample " + path + " could not be written" + why + "; no sample after it was written");
        sample_write_failed = true;
        ++l.skipped;
        return;
      }
      done.push_back(path);
      size_sum += size;
    }
    l.written += static_cast<int>(done.size());
    l.bytes += size_sum;
    sample_bytes[k] += size_sum;
  }

  double cpmE1() const { return dev.e1->countsPerMm() * 1000.0; }  // counts per metre
  double cpmE2() const { return dev.e2->countsPerMm() * 1000.0; }

  /// An encoder's reads: a failure is said once, not at every tick it lasts, and when the
  /// encoder answers again, with the reads that failed meanwhile.
  struct ReadWatch {
    long failed = 0;             ///< reads failed since the last that did not
    double since_s = 0.0, last_s = 0.0;  ///< the ticks of the first and the last of them
    std::string said;            ///< the failure said last (another kind is said too)
    std::optional<std::int64_t> last_count;  ///< the last count read, at the tick last_count_s
    double last_count_s = 0.0;
  } reads_e1, reads_e2;
  double tick_now_s = 0.0;  ///< the current tick's time (the clock is not read again for this)

  std::optional<std::int64_t> readCount(hal::Encoder* e) {
    ReadWatch& w = e == dev.e1 ? reads_e1 : reads_e2;
    auto r = e->read();
    if (!r.ok()) {
      if (w.failed++ == 0) w.since_s = tick_now_s;
      w.last_s = tick_now_s;
      const std::string kind = hal::toString(r.status);  // a failure of each kind is said once
      if (kind != w.said) {
        alarms.push_back("encoder " + e->name() + ": " + kind + ": " + r.message + " (said once; and again when it answers)");
        w.said = kind;
      }
      return std::nullopt;
    }
    if (w.failed > 0) alarms.push_back(readsFailed(e, w, "answers again, after"));
    w.failed = 0;
    w.said.clear();
    w.last_count = r.value->count;
    w.last_count_s = tick_now_s;
    return r.value->count;
  }

  /// An edge seen while its encoder does not answer: the count it would read now, from the last
  /// it read and the travel since at `travel_speed_m_s` (nullopt: it has read none).
  std::optional<std::int64_t> countByTravel(const ReadWatch& w, double cpm, double travel_speed_m_s) const {
    if (!w.last_count) return std::nullopt;
    return *w.last_count + static_cast<std::int64_t>(std::llround(std::max(0.0, travel_speed_m_s) *
                                                                  std::max(0.0, tick_now_s - w.last_count_s) * cpm));
  }

  std::string e2HeadLost() const {
    return "its billet's head reached the 3D camera while encoder " + dev.e2->name() +
           " did not answer: it cannot be placed there";
  }

  /// "encoder E <verb> N failed reads at t_first-t_last s".
  static std::string readsFailed(hal::Encoder* e, const ReadWatch& w, const char* verb) {
    std::ostringstream m;
    m << "encoder " << e->name() << " " << verb << " " << w.failed << " failed read" << (w.failed == 1 ? "" : "s")
      << std::fixed << std::setprecision(3) << ", at " << w.since_s;
    if (w.failed > 1) m << "-" << w.last_s;
    m << " s";
    return m.str();
  }

  /// Where the edge of an eye just seen came, on encoder `e` (read_now: its count read now;
  /// since_s: the eye's time since its last reading, a tick before the first): the count its
  /// module latched at the edge, when it has a new one in this direction within the travel a
  /// billet can make since that reading, else read_now, up to a tick of travel after the edge.
  std::int64_t edgeCount(hal::Encoder* e, LatchWatch& w, bool rising, std::int64_t read_now, double cpm,
                         double since_s) {
    if (tick_now_s < w.retry_s) return read_now;  // it did not answer lately: said then
    const auto l = e->latch();
    std::string why, kind;  // kind: what is said once
    if (!l.ok()) {
      if (l.status != hal::Status::kUnsupported) {
        kind = std::string("read ") + hal::toString(l.status);
        std::ostringstream m;
        m << "its latch could not be read: " << hal::toString(l.status) << (l.message.empty() ? "" : ": " + l.message)
          << "; it is not read again for " << cfg.latch_retry_s << " s";
        why = m.str();
        w.retry_s = tick_now_s + cfg.latch_retry_s;
      }
    } else {
      const hal::EncoderLatch& v = *l.value;
      const std::int64_t lag = read_now - v.count;
      const double since = std::isfinite(since_s) ? std::max(0.0, since_s) : cfg.tick_s;
      const double max_lag = kLatchMaxSpeedMps * (since + cfg.tick_s) * cpm + 2.0;
      std::ostringstream m;
      if (v.sequence == 0) {
        kind = "none";
        m << "it has latched no edge";
      } else if (v.sequence == w.sequence) {
        kind = "same";
        m << "its latch still holds the edge taken before";
      } else if (v.rising != rising) {
        kind = "direction";
        m << "its last latched edge was " << (v.rising ? "rising" : "falling");
      } else if (lag < -2 || static_cast<double>(lag) > max_lag) {
        kind = "lag";
        m << "its latched count lies " << lag << " counts behind the count read, more than a billet travels between two readings of the eye";
      } else {
        w.sequence = v.sequence;
        w.said.clear();
        return v.count;
      }
      why = m.str();
    }
    if (!why.empty() && kind != w.said) {
      alarms.push_back("encoder " + e->name() + ": the eye's " + (rising ? "rising" : "falling") + " edge is placed at the count read: " +
                       why + "; its edges may be up to a tick of travel late until it latches again");
      w.said = kind;
    }
    return read_now;
  }

  /// Head of billet b past the 3D camera's plane y_3d = 0, m (nullopt before it got there), in
  /// E1's units (the flaws' positions on the billet are E1's): E2's travel times b.e1_per_e2.
  std::optional<double> pastCamera3d(const BilletTrack& b, std::int64_t e2) const {
    if (!b.e2_head) return std::nullopt;
    if (b.e2_tail) {
      return pastCamera3dAtTail(b) +
             b.e1_per_e2 * b.e2_tail_speed_m_s * std::max(0.0, dev.clock->nowS() - b.e2_tail_s);
    }
    return b.e1_per_e2 * (static_cast<double>(e2 - *b.e2_head) / cpmE2() - cfg.camera3d_offset_m);
  }
  /// Head of billet b past the 3D camera's plane when its tail left E2 (b.e2_head and e2_tail
  /// set), in E1's units.
  double pastCamera3dAtTail(const BilletTrack& b) const {
    return b.e1_per_e2 * (static_cast<double>(*b.e2_tail - *b.e2_head) / cpmE2() - cfg.camera3d_offset_m);
  }
  /// The chalk's distance past the 3D camera in E1's units on billet b (pastCamera3d's).
  double chalkOffset(const BilletTrack& b) const { return b.e1_per_e2 * cfg.chalk_offset_m; }
  double chalkOffset(const FlawRecord& r) const {
    const BilletTrack* b = billetByIndex(r.billet);
    return b ? chalkOffset(*b) : cfg.chalk_offset_m;
  }

  /// controller.e1_scale_from_e2: the last billet the detection eye sees, while E2 rolls on it
  /// too, gets E1's travel per metre of E2's over the stretch since both first rolled on it.
  /// e1: E1's count read this tick while the eye saw a billet (nullopt: not read). The stretch
  /// begins at a tick where both wheels moved since the tick before (E2's wheel may meet the head
  /// after its eye), and the scale is updated only at ticks where E1 moved since its last update:
  /// a wheel that left the billet before the eye saw the tail (it stands upstream of the eye)
  /// stands still while E2 goes on, and that stretch is not E1's travel.
  void measureE1Scale(std::optional<std::int64_t> e1, std::int64_t e2) {
    const std::optional<std::int64_t> prev_e1 = scale_prev_e1, prev_e2 = scale_prev_e2;
    scale_prev_e1 = e1;
    scale_prev_e2 = e2;
    if (!cfg.e1_scale_from_e2 || !e1 || !eye_detection || billets.empty()) return;
    BilletTrack& b = billets.back();
    if (b.e1_tail || !b.e2_head || b.e2_tail || b.e1_scale_refused) return;  // not under both wheels
    if (!b.common_e1_0) {
      if (prev_e1 && prev_e2 && *e1 != *prev_e1 && e2 != *prev_e2) {
        b.common_e1_0 = *e1;
        b.common_e2_0 = e2;
        b.common_e1_last = *e1;
      }
      return;
    }
    if (*e1 == b.common_e1_last) return;
    const double d1 = static_cast<double>(*e1 - *b.common_e1_0) / cpmE1();
    const double d2 = static_cast<double>(e2 - *b.common_e2_0) / cpmE2();
    if (d2 < cfg.e1_scale_min_travel_m) return;
    b.common_e1_last = *e1;
    const double scale = d1 / d2;
    if (std::abs(scale - 1.0) <= cfg.e1_scale_max_deviation) {
      b.e1_per_e2 = scale;
      b.common_m = d2;
      return;
    }
    // Refused for the rest of the billet: a scale that came and went near the limit would move
    // its flaws' tracking back and forth.
    b.e1_per_e2 = 1.0;
    b.e1_scale_refused = true;
    std::ostringstream m;
    m << std::fixed << std::setprecision(2) << "encoders " << dev.e1->name() << " and " << dev.e2->name()
      << " disagree on billet " << b.index << ": " << dev.e1->name() << " read " << std::abs(scale - 1.0) * 100.0
      << "% " << (scale < 1.0 ? "less" : "more") << " than " << dev.e2->name() << " over " << d2
      << " m while both rolled on it, beyond the " << cfg.e1_scale_max_deviation * 100.0
      << "% limit; a wheel slips or a counts-per-mm setting is wrong, and the billet's flaws are tracked by "
      << dev.e2->name() << "'s count unscaled";
    alarms.push_back(m.str());
  }
  /// What the scale of billet b is, for a flaw's report (controller.e1_scale_from_e2).
  std::string e1ScaleNote(const BilletTrack& b) const {
    if (b.e1_scale_refused) return "refused: beyond the limit (see the alarms)";
    if (b.common_m <= 0.0) return "not measured: no stretch of the billet under both wheels before its flaw was marked";
    std::ostringstream m;
    m << std::fixed << std::setprecision(2) << "measured over " << b.common_m << " m under both wheels";
    return m.str();
  }

  const BilletTrack* billetByIndex(int index) const {
    for (const auto& b : billets)
      if (b.index == index) return &b;
    return nullptr;
  }
  BilletTrack* billetByIndex(int index) {
    return const_cast<BilletTrack*>(std::as_const(*this).billetByIndex(index));
  }

  void unmark(Work& w, const std::string& why) {
    FlawRecord& r = records[w.record];
    r.outcome = Outcome::kUnmarked;
    r.reason = why;
    w.stage = Stage::kDone;
    alarms.push_back("flaw " + std::to_string(r.id) + " unmarked: " + why);
  }

  void finishDetectors(BilletTrack& b) {
    if (b.detection_finished) return;
    b.detection_finished = true;
    b.det_a->finish();
    b.det_b->finish();
    collectFlaws(b);
    // A stretch of the billet in no frame at either end: a flaw there cannot have been seen.
    if (!b.e1_tail) return;
    const double length_mm = static_cast<double>(*b.e1_tail - b.e1_head) / (cpmE1() * 1e-3);
    for (auto [det, cam] : {std::pair{b.det_a.get(), dev.camera_a}, std::pair{b.det_b.get(), dev.camera_b}}) {
      const pipeline::FlawDetector::Coverage c = det->coverage();
      std::vector<std::string> unseen;
      std::ostringstream m;
      m << std::fixed << std::setprecision(1);
      auto said = [&] {
        unseen.push_back(m.str());
        m.str("");
      };
      if (!std::isfinite(c.from_mm)) {
        m << "no frame of billet " << b.index << " (" << length_mm << " mm long)";
        said();
      } else {
        if (c.from_mm > cfg.coverage_tolerance_mm) {
          m << "billet " << b.index << "'s first " << c.from_mm
            << " mm from its head were in no frame; a flaw there cannot have been seen";
          said();
        }
        if (length_mm - c.to_mm > cfg.coverage_tolerance_mm) {
          m << "billet " << b.index << "'s last " << length_mm - c.to_mm << " mm (from " << c.to_mm
            << " mm to its tail at " << length_mm << " mm) were in no frame; a flaw there cannot have been seen";
          said();
        }
        // Between frames: one line for the billet, with the longest stretch.
        int n = 0;
        double total = 0.0;
        std::pair<double, double> longest{0.0, 0.0};
        for (const auto& g : c.gaps_mm) {
          if (g.second - g.first <= cfg.coverage_tolerance_mm) continue;
          ++n;
          total += g.second - g.first;
          if (g.second - g.first > longest.second - longest.first) longest = g;
        }
        if (n > 0) {
          m << n << " stretch" << (n > 1 ? "es" : "") << " of billet " << b.index << " between frames, " << total
            << " mm in all, were in no frame (the longest " << longest.second - longest.first << " mm from "
            << longest.first << " mm): a flaw there cannot have been seen whole (frames triggered further "
            << "apart than they reach along?)";
          said();
        }
      }
      if (unseen.empty()) continue;
      std::string problem = "camera " + cam->name() + ": " + unseen[0];
      for (size_t i = 1; i < unseen.size(); ++i) problem += "; " + unseen[i];
      frame_problems.push_back(problem);
    }
  }

  /// x2d_perspective: the section in the trigger that saw the flaw's start, from the corner glow
  /// both cameras found in it, and the flaw's column mapped through it.
  void correctPerspective(const BilletTrack& b, FlawRecord& r) const {
    if (!cfg.x2d_perspective || !cfg.detection.track_face_edges) return;
    const pipeline::Face face = r.detection.face;
    const pipeline::FlawDetector& own = face == pipeline::Face::kA ? *b.det_a : *b.det_b;
    const pipeline::FlawDetector& other = face == pipeline::Face::kA ? *b.det_b : *b.det_a;
    const double start = r.detection.start_mm;
    const pipeline::FrameReport* mine = nullptr;
    for (const auto& f : own.frames()) {
      if (f.status == pipeline::FrameStatus::kOk && f.used_from_mm <= start && start <= f.used_to_mm + 1e-9) mine = &f;
    }
    if (!mine) {
      r.x2d_note = "no perspective: the frame of the start is not known";
      return;
    }
    const pipeline::FrameReport* theirs = nullptr;  // the same trigger in the other camera
    for (const auto& f : other.frames()) {
      if (f.status == pipeline::FrameStatus::kOk && std::abs(f.row0_mm - mine->row0_mm) < 1.0) theirs = &f;
    }
    if (!theirs) {
      r.x2d_note = "no perspective: the other camera has no frame of that trigger";
      return;
    }
    auto view = [&](const pipeline::DetectionCameraConfig& c) {
      pipeline::MtFaceView v;
      v.mm_per_px = c.mm_per_px;
      v.flip_columns = c.flip_columns;
      const double centre_mm = 0.5 * (c.face_min_x2d_mm + c.face_max_x2d_mm);
      v.axis_px = c.x_origin_px + (c.flip_columns ? -1.0 : 1.0) * centre_mm / c.mm_per_px;
      return v;
    };
    pipeline::MtSectionGeometry g;
    g.width_mm = cfg.camera_a.face_max_x2d_mm - cfg.camera_a.face_min_x2d_mm;
    g.glow_inset_mm = cfg.detection.edge_glow_inset_mm;
    g.standoff_mm = cfg.mt_standoff_m * 1e3;
    g.a = view(cfg.camera_a);
    g.b = view(cfg.camera_b);
    const pipeline::FrameReport& fa = face == pipeline::Face::kA ? *mine : *theirs;
    const pipeline::FrameReport& fb = face == pipeline::Face::kA ? *theirs : *mine;
    const pipeline::MtSectionPose pose = pipeline::solveMtSection(g, fa.edge_lo_px, fa.edge_hi_px, fb.edge_lo_px, fb.edge_hi_px);
    if (!pose.ok) {
      r.x2d_note = "no perspective: " + pose.message;
      return;
    }
    // The flaw's column in that frame, from x_2d as the detector read it there.
    const pipeline::DetectionCameraConfig& c = face == pipeline::Face::kA ? cfg.camera_a : cfg.camera_b;
    const double centre_mm = 0.5 * (c.face_min_x2d_mm + c.face_max_x2d_mm);
    const double column = 0.5 * (mine->edge_lo_px + mine->edge_hi_px) +
                          (c.flip_columns ? -1.0 : 1.0) * (r.detection.x2d_mm - centre_mm) / c.mm_per_px;
    const double delta = pipeline::perspectiveX2dCorrection(g, face, pose, column);
    if (!std::isfinite(delta)) {
      r.x2d_note = "no perspective: the flaw's column maps off the face";
      return;
    }
    r.detection.x2d_mm += delta;
    r.x2d_perspective_mm = delta;
    r.mt_section_roll_deg = pose.roll_rad * 180.0 / M_PI;
  }

  void collectFlaws(BilletTrack& b) {
    for (pipeline::FlawDetector* d : {b.det_a.get(), b.det_b.get()}) {
      for (pipeline::DetectedFlaw& f : d->takeFlaws()) {
        FlawRecord r;
        r.id = next_flaw++;
        r.billet = b.index;
        r.detection = std::move(f);
        correctPerspective(b, r);
        r.mode = cfg.mode;
        r.t_detected_s = dev.clock->nowS();
        records.push_back(std::move(r));
        Work w;
        w.record = records.size() - 1;
        const FlawRecord& rec = records.back();
        const double start = rec.detection.start_mm * 1e-3;
        const double len = rec.detection.length_mm * 1e-3;
        if (cfg.mode == RelocMode::kLine) {
          for (int i = 0; i < cfg.line_samples; ++i) {
            w.capture_along_m.push_back(start + len * i / (cfg.line_samples - 1));
          }
        } else if (cfg.mode != RelocMode::kNone) {
          w.capture_along_m.push_back(start);
        }
        if (cfg.mode == RelocMode::kNone) w.stage = Stage::kScheduled;
        work.push_back(std::move(w));
        if (b.e2_head_lost) unmark(work.back(), e2HeadLost());
      }
    }
  }

  /// tick_s: the tick's time (the clock is not read again for the eyes: a recorded session
  /// replays by the clock's events).
  void pollDetection(double tick_s) {
    auto eye = dev.io->photoEye("detection");
    if (eye.ok()) {
      const bool now = *eye.value;
      const double t_eye = tick_s;
      if (now && !eye_detection) {
        std::optional<std::int64_t> c = readCount(dev.e1);
        const bool by_last = !c;
        if (by_last) {
          // E1 stands still between billets (its wheel rolls on them): its last count is where
          // this head came. Placed there, the billet keeps its place in the line's order.
          c = reads_e1.last_count;
          alarms.push_back("the detection eye saw a billet's head while encoder " + dev.e1->name() + " did not answer: " +
                           (c ? "it is placed at E1's last count"
                              : "the billet cannot be placed, and its flaws are not looked for"));
        }
        if (c) {
          const double t_read = by_last ? tick_now_s : dev.clock->nowS();
          const std::int64_t head = by_last ? *c : edgeCount(dev.e1, latch_e1, true, *c, cpmE1(), t_eye - detection_read_s);
          BilletTrack b;
          b.index = next_billet++;
          b.e1_head = head + static_cast<std::int64_t>(std::llround(cfg.detection_offset_m * cpmE1()));
          pipeline::DetectionCameraConfig ca = cfg.camera_a, cb = cfg.camera_b;
          ca.head_count = cb.head_count = b.e1_head;
          ca.counts_per_mm = cb.counts_per_mm = cpmE1() * 1e-3;
          b.det_a = std::make_unique<pipeline::FlawDetector>(pipeline::Face::kA, ca, cfg.detection);
          b.det_b = std::make_unique<pipeline::FlawDetector>(pipeline::Face::kB, cb, cfg.detection);
          b.e1_head_raw = *c;  // with e1_head_s, for E1's speed over the billet
          b.e1_head_s = t_read;
          b.e1_clear_s = detection_clear_s;
          e1_seen = *c;
          e1_seen_s = b.e1_head_s;
          if (std::getenv("BILLETMARK_DEBUG")) {
            std::fprintf(stderr, "t=%.2f billet %d head at E1 %lld\n", dev.clock->nowS(), b.index,
                         static_cast<long long>(b.e1_head));
          }
          billets.push_back(std::move(b));
        }
      } else if (!now && eye_detection && !billets.empty() && billets.back().e1_tail) {
        alarms.push_back("the detection eye saw the tail of a billet whose head was not placed");
      } else if (!now && eye_detection && !billets.empty()) {
        std::optional<std::int64_t> c = readCount(dev.e1);
        const bool by_travel = !c;
        if (by_travel) {
          // Carried on from E1's last count at the speed it measured over the billet.
          const BilletTrack& b = billets.back();
          const double v = e1_seen_s > b.e1_head_s ? static_cast<double>(e1_seen - b.e1_head_raw) / cpmE1() /
                                                         (e1_seen_s - b.e1_head_s)
                                                   : speed_m_s;
          c = countByTravel(reads_e1, cpmE1(), v);
          alarms.push_back("the detection eye saw billet " + std::to_string(b.index) + "'s tail while encoder " +
                           dev.e1->name() + " did not answer: " +
                           (c ? "its tail is placed by its speed from E1's last count"
                              : "its length is not known, and its detection ends with the run"));
        }
        if (c) {
          BilletTrack& b = billets.back();
          const double t_read = by_travel ? tick_now_s : dev.clock->nowS();
          const std::int64_t tail =
              by_travel ? *c : edgeCount(dev.e1, latch_e1, false, *c, cpmE1(), t_eye - detection_read_s);
          b.e1_tail = tail + static_cast<std::int64_t>(std::llround(cfg.detection_offset_m * cpmE1()));
          b.e1_tail_s = t_read;
          // E1 stood still while the eye still saw the billet: its wheel left the billet first
          // (it stands upstream of the eye). The billet moved on at the speed E1 measured over
          // it, and its length is read with that travel; its frames stopped with the wheel.
          // (E1 is read at every tick while the eye sees a billet, on the controller's clock: a
          // plant camera's frame timestamp may be its arrival, not its exposure.) On a creeping
          // line E1's count itself changes less often than e1_standstill_s: the wheel stood
          // still only if the billet moved on by more than two of its counts meanwhile.
          const double stood_s = b.e1_tail_s - e1_seen_s;
          const double v_m_s = e1_seen_s > b.e1_head_s ? static_cast<double>(e1_seen - b.e1_head_raw) / cpmE1() /
                                                             (e1_seen_s - b.e1_head_s)
                                                       : 0.0;
          const double missed_m = std::max(0.0, v_m_s * stood_s);
          // E1 must still read what it read when it last moved: reads that failed meanwhile
          // (not taken as E1's) leave e1_seen behind a wheel that went on counting.
          const bool e1_unmoved = !by_travel && std::llabs(*c - e1_seen) <= 2;
          if (e1_unmoved && stood_s > cfg.e1_standstill_s && missed_m * cpmE1() > 2.0) {
            *b.e1_tail += static_cast<std::int64_t>(std::llround(missed_m * cpmE1()));
            std::ostringstream m;
            m << std::fixed << std::setprecision(2) << "encoder " << dev.e1->name() << " stood still for " << stood_s
              << " s before the detection eye saw billet " << b.index << "'s tail (" << std::setprecision(1)
              << missed_m * 1e3 << " mm at the " << std::setprecision(3) << v_m_s
              << " m/s it measured): its wheel left the billet first, and its length is read with that "
                 "travel added; E1's wheel belongs at the detection eye, or the frames stop short of the tail";
            frame_problems.push_back(m.str());
          }
          // The frames that showed the tail showed what lies behind it too: its end face seen
          // obliquely, the gap, the next billet's head. Nothing there is this billet's surface.
          const double length_mm = static_cast<double>(*b.e1_tail - b.e1_head) / (cpmE1() * 1e-3);
          if (b.det_a) b.det_a->setBilletLength(length_mm);
          if (b.det_b) b.det_b->setBilletLength(length_mm);
        }
      }
      eye_detection = now;
      detection_read_s = t_eye;
      if (!now) detection_clear_s = dev.clock->nowS();
    }
    // While the eye sees a billet, when E1 last moved (its wheel may leave the billet first).
    e1_tick.reset();
    if (eye_detection) {
      const auto c = readCount(dev.e1);
      e1_tick = c;
      if (c && *c != e1_seen) {
        e1_seen = *c;
        e1_seen_s = dev.clock->nowS();
      }
    }
    for (auto [cam, face] : {std::pair{dev.camera_a, pipeline::Face::kA},
                             std::pair{dev.camera_b, pipeline::Face::kB}}) {
      CameraWatch& watch = face == pipeline::Face::kA ? watch_a : watch_b;
      for (;;) {
        auto f = cam->grab(0.0);
        if (!f.ok()) {
          // No frame yet is the usual answer; anything else is a fault, said once until a
          // frame comes again (a frame lost here may have held part of a flaw).
          if (f.status != hal::Status::kTimeout && !watch.failing) {
            frame_problems.push_back(std::string("camera ") + cam->name() + ": no frame: " + hal::toString(f.status) +
                                     (f.message.empty() ? std::string() : ": " + f.message));
          }
          watch.failing = f.status != hal::Status::kTimeout;
          break;
        }
        watch.failing = false;
        if (!f.value->encoder_count && !watch.said_no_count) {
          frame_problems.push_back(std::string("camera ") + cam->name() + " frame " +
                                   std::to_string(f.value->frame_id) +
                                   ": no encoder count latched with it, so it cannot be placed on the billet "
                                   "(nor can later frames without one)");
          watch.said_no_count = true;
        }
        if (billets.empty() || !f.value->encoder_count) continue;
        const std::int64_t count = *f.value->encoder_count;
        // The billet the frame shows: the latest whose head E1 had counted at its exposure, or
        // that the eye saw come between its last two readings before the exposure (the frame the
        // eye's edge triggers: without a latch, its count lies short of the head's, read up to a
        // tick later). A
        // frame exposed before a tail and delivered after the next head is still its billet's.
        BilletTrack* shown = nullptr;
        for (auto it = billets.rbegin(); it != billets.rend() && !shown; ++it)
          if (count >= it->e1_head || f.value->timestamp_s > it->e1_clear_s) shown = &*it;
        if (!shown || shown->detection_finished) continue;  // ahead of every head, or done
        BilletTrack& b = *shown;
        if (b.e1_tail && count > *b.e1_tail) {
          finishDetectors(b);  // the frame lies behind the tail: the billet is done
          continue;
        }
        if (!cfg.sample_dir.empty() && cfg.sample_every > 0 &&
            f.value->frame_id % static_cast<std::uint64_t>(cfg.sample_every) == 0) {
          char name[96];
          std::snprintf(name, sizeof name, "mt_%s_billet%d_frame%05llu.png", pipeline::toString(face), b.index,
                        static_cast<unsigned long long>(f.value->frame_id));
          writeSample(false, {{name, &f.value->image}});
        }
        pipeline::FlawDetector& d = face == pipeline::Face::kA ? *b.det_a : *b.det_b;
        const auto rep = d.push(f.value->image, count);
        if (std::getenv("BILLETMARK_DEBUG") && f.value->frame_id % 20 == 0) {
          std::fprintf(stderr, "t=%.2f billet %d face %s frame %llu count %lld row0 %.1f mm\n", dev.clock->nowS(),
                       b.index, pipeline::toString(face), static_cast<unsigned long long>(f.value->frame_id),
                       static_cast<long long>(count), rep.row0_mm);
        }
        if (rep.status != pipeline::FrameStatus::kOk) {
          frame_problems.push_back(std::string("camera ") + cam->name() + " frame " +
                                   std::to_string(f.value->frame_id) + ": " +
                                   pipeline::toString(rep.status) + ": " + rep.message);
        }
      }
    }
    // E1's wheel leaves a billet with its tail, and its frames stop: the billet's detection
    // ends once those still on their way have had their time.
    for (auto& b : billets) {
      if (!b.detection_finished && b.e1_tail && dev.clock->nowS() >= b.e1_tail_s + cfg.tail_frames_grace_s)
        finishDetectors(b);
    }
    for (auto& b : billets)
      if (!b.detection_finished) collectFlaws(b);
  }

  void poll3dStation(double tick_s) {
    auto eye = dev.io->photoEye("camera3d");
    if (eye.ok()) {
      const bool now = *eye.value;
      const double t_eye = tick_s;
      if (now && !eye_camera3d) {
        const auto c = readCount(dev.e2);
        const std::int64_t head = c ? edgeCount(dev.e2, latch_e2, true, *c, cpmE2(), t_eye - camera3d_read_s) : 0;
        for (auto& b : billets) {
          if (b.e2_head || b.e2_head_lost) continue;
          if (c) {
            b.e2_head = head;
          } else {
            // Its flaws cannot be placed under the 3D camera or the chalk.
            b.e2_head_lost = true;
            for (Work& w : work) {
              if (w.stage != Stage::kDone && records[w.record].billet == b.index)
                unmark(w, e2HeadLost());
            }
          }
          break;
        }
      }
      if (!now && eye_camera3d) {
        std::optional<std::int64_t> c = readCount(dev.e2);
        const bool by_travel = !c;
        if (by_travel) {
          c = countByTravel(reads_e2, cpmE2(), speed_m_s);
          alarms.push_back("the 3D camera's eye saw a billet's tail while encoder " + dev.e2->name() + " did not answer: " +
                           (c ? "it is placed by the line speed from E2's last count" : "it cannot be placed"));
        }
        if (c) {
          const double t_read = by_travel ? tick_now_s : dev.clock->nowS();
          const std::int64_t tail =
              by_travel ? *c : edgeCount(dev.e2, latch_e2, false, *c, cpmE2(), t_eye - camera3d_read_s);
          for (auto& b : billets) {
            if (b.e2_head && !b.e2_tail) {
              b.e2_tail = tail;
              // The tail left the eye when E2 counted what it latched: the travel since, back at
              // the line's speed (E2 may have left the billet first and stood still), and no
              // further back than the eye's last reading.
              const double back_s = speed_m_s > 0.0 ? static_cast<double>(*c - tail) / cpmE2() / speed_m_s : 0.0;
              const double since_s = std::isfinite(camera3d_read_s) ? std::max(0.0, t_read - camera3d_read_s) : cfg.tick_s;
              b.e2_tail_s = t_read - std::clamp(back_s, 0.0, since_s);
              b.e2_tail_speed_m_s = speed_m_s;
              a_tail_left_e2 = true;
              break;
            }
          }
        }
      }
      eye_camera3d = now;
      camera3d_read_s = t_eye;
    }
  }

  /// Travel past the 3D camera at which the pen must touch for flaw `r` (its start at the chalk,
  /// less the overdraw).
  double pressAt(const FlawRecord& r) const {
    return r.detection.start_mm * 1e-3 + chalkOffset(r) - cfg.overdraw_m;
  }
  /// Targets in M moved into the surface along the tool by the press depth (the compliant
  /// holder takes it up).
  void pressIn(std::vector<Eigen::Vector3d>& targets_m) const {
    for (auto& t : targets_m) t += cfg.press_depth_m * cfg.tool_axis_m.normalized();
  }

  /// When a result computed now may be used (the latency model), its CPU time rounded up to
  /// `quantum_s` (the relocalization's, latency_quantum_s, unless said).
  double latencyFor(double cpu_ms) const { return latencyFor(cpu_ms, cfg.latency_quantum_s); }
  double latencyFor(double cpu_ms, double quantum_s) const {
    double latency_s = 0.0;
    if (cfg.latency == LatencyModel::kMeasured) {
      latency_s = cpu_ms * 1e-3;
      const double q = quantum_s > 0.0 ? std::max(quantum_s, cfg.tick_s) : 0.0;
      if (q > 0.0) latency_s = std::ceil(latency_s / q - 1e-9) * q;
    }
    if (cfg.latency == LatencyModel::kFixed) latency_s = cfg.fixed_latency_s;
    return latency_s;
  }

  /// pose_refresh: a second 3D frame shortly before each relocalized flaw's press, and the
  /// chalk's target moved with the billet; refresh_track: such frames one after another until
  /// the stroke ends.
  void stepRefresh(double now, std::int64_t e2) {
    if (!cfg.pose_refresh || cfg.mode == RelocMode::kNone) return;
    for (size_t wi = 0; wi < work.size(); ++wi) {
      Work& w = work[wi];
      FlawRecord& r = records[w.record];
      BilletTrack* b = billetByIndex(r.billet);
      if (!b || w.fallback_none || !w.frame0 || w.points_cam.empty()) continue;
      const double v = std::max(1e-3, lineSpeed(*b));
      const auto past = pastCamera3d(*b, e2);
      if (!past) continue;
      for (auto it = w.refresh_pending.begin(); it != w.refresh_pending.end();) {
        if (now < it->ready_s - 1e-9) {
          ++it;
          continue;
        }
        const Work::PendingRefresh pr = std::move(*it);
        it = w.refresh_pending.erase(it);
        applyRefresh(wi, pr, *past);
      }
      if (w.refresh == Work::Refresh::kCapturing) {
        fetchRefresh(w, r, now);
        continue;
      }
      if (w.refresh == Work::Refresh::kDone) continue;
      const bool tracking = cfg.refresh_track && (w.refresh_frames > 0 || r.refreshes > 0 || !w.refresh_pending.empty());
      if (w.stage == Stage::kDone || (w.stage != Stage::kScheduled && !(tracking && w.stage == Stage::kPressing))) {
        if (w.stage == Stage::kDone) w.refresh = Work::Refresh::kDone;
        continue;
      }
      const double press_at = pressAt(r);
      const double to_press_s = (press_at - cfg.pen_lead_s * v - *past) / v;
      if (to_press_s > cfg.refresh_lead_s) continue;
      // A result must come while it can still move the chalk: before the press, or (tracking)
      // before the lift.
      const double end = (r.detection.start_mm + r.detection.length_mm) * 1e-3;
      const double to_lift_s = (end + chalkOffset(*b) + cfg.overdraw_m - cfg.lift_lead_s * v - *past) / v;
      const double left_s = tracking ? to_lift_s : to_press_s;
      if (b->e1_tail && *past > static_cast<double>(*b->e1_tail - b->e1_head) / cpmE1() - 0.1) {
        if (r.refreshes == 0) r.refresh_note = "no refresh: the section under the 3D camera is off the billet";
        w.refresh = Work::Refresh::kDone;
        continue;
      }
      if (camera3d_busy && left_s >= cfg.refresh_min_s) continue;
      // A flaw about to reach the camera needs it more.
      bool wanted = false;
      for (const Work& o : work) {
        if (o.stage != Stage::kWaitCapture) continue;
        const BilletTrack* ob = billetByIndex(records[o.record].billet);
        const auto op = ob ? pastCamera3d(*ob, e2) : std::nullopt;
        const double at = o.capture_along_m[o.next_capture];
        const double to_arrive = op ? (at - *op) / v : -(at + 1.0) / v;  // not seen yet: far
        if (to_arrive < cfg.refresh_guard_s && (op || at < 1.0)) wanted = true;
      }
      if (wanted && left_s > cfg.refresh_min_s) continue;
      if (wanted || left_s < cfg.refresh_min_s) {
        if (r.refreshes == 0 && w.refresh_pending.empty()) {
          r.refresh_note = wanted ? "no refresh: the 3D camera was needed for arriving flaws"
                                  : "no refresh: the 3D camera was busy until too late";
        }
        w.refresh = Work::Refresh::kDone;
        continue;
      }
      if (dev.camera3d->trigger() == hal::Status::kOk) {
        camera3d_busy = true;
        camera3d_owner = wi;
        w.refresh = Work::Refresh::kCapturing;
        w.refresh_trigger_s = now;
        w.refresh_trigger_past_m = *past;
        ++w.refresh_frames;
      }
    }
    // A refreshed target of the flaw that holds the manipulator: moved to once the arm is still
    // (tracking: with the pen down too).
    for (size_t wi = 0; wi < work.size(); ++wi) {
      Work& w = work[wi];
      if (!w.retarget) continue;
      FlawRecord& r = records[w.record];
      const bool may_move = w.stage == Stage::kScheduled || (cfg.refresh_track && w.stage == Stage::kPressing);
      if (!may_move || manipulator_owner != static_cast<int>(wi)) {
        w.retarget = false;
        if (w.stage != Stage::kScheduled && !cfg.refresh_track) {
          r.refresh_note = "refresh measured, but the arm was already marking";
          r.refresh_shift_cam.reset();
        }
        continue;
      }
      // Mode line follows its targets itself while the pen is down.
      if (w.stage == Stage::kPressing && r.targets_m.size() > 1) {
        w.retarget = false;
        continue;
      }
      const auto st = dev.manipulator->state();
      if (!st.ok() || *st.value != hal::ManipulatorState::kIdle) continue;
      if (moveArm(r.targets_m.front()) == hal::Status::kOk) {
        w.retarget = false;
        r.commanded.push_back({now, r.targets_m.front(), w.points_frame_s});
      }
    }
  }

  /// The refresh frame being acquired for w: measured once it is there.
  void fetchRefresh(Work& w, FlawRecord& r, double now) {
    const Work::Refresh next = cfg.refresh_track ? Work::Refresh::kNone : Work::Refresh::kDone;
    auto f = dev.camera3d->fetch(0.0);
    if (f.ok()) {
      camera3d_busy = false;
      double cpu_ms = 0.0;
      std::string why;
      const std::optional<BilletFrame> frame = measureFrame(*f.value, cfg, cpu_ms, why);
      r.latencies.push_back({"refresh", cpu_ms});
      if (frame) {
        const Exposure e = exposure(r, *f.value, w.refresh_trigger_past_m, w.refresh_trigger_s, now);
        const Work::PendingRefresh pr{*frame, e.past_m, e.t_s, now + latencyFor(cpu_ms, cfg.refresh_latency_quantum_s)};
        w.refresh_pending.push_back(pr);
        if (cfg.refresh_track) shareFrame(w, pr);
      } else if (r.refreshes == 0) {
        r.refresh_note = "no refresh: " + why;
      }
      w.refresh = next;
    } else if (now - w.refresh_trigger_s > cfg.acquisition_timeout_s) {
      camera3d_busy = false;
      if (r.refreshes == 0) r.refresh_note = "no refresh: the 3D frame was not acquired";
      w.refresh = next;
    }
  }

  /// Tracking: a 3D frame measured the billet, so it moves every other flaw of that billet that
  /// waits for the chalk or is being marked.
  void shareFrame(const Work& from, const Work::PendingRefresh& pr) {
    const int billet = records[from.record].billet;
    for (Work& o : work) {
      if (&o == &from || records[o.record].billet != billet || o.fallback_none || !o.frame0 || o.points_cam.empty())
        continue;
      if (o.stage == Stage::kScheduled || o.stage == Stage::kPressing) o.refresh_pending.push_back(pr);
    }
  }

  /// A measured refresh frame moved into w's points and targets: the billet moved rigidly since
  /// the relocalization, so each point keeps its place in the billet's frame, and the transport
  /// to the chalk runs along the ridge as it lies now rather than then.
  void applyRefresh(size_t wi, const Work::PendingRefresh& pr, double past_now) {
    Work& w = work[wi];
    FlawRecord& r = records[w.record];
    if (w.stage != Stage::kScheduled && !(cfg.refresh_track && w.stage == Stage::kPressing)) {
      if (r.refreshes == 0) r.refresh_note = "no refresh: it came after the press";
      return;
    }
    // A frame older than the one that moved the points last, or than the flaw's own 3D frame
    // (another flaw's relocalization, shared), has nothing newer to say.
    if (w.points_frame_s && pr.exposure_s <= *w.points_frame_s) return;
    if (pr.exposure_s <= w.capture_exposure_s) return;
    if (w.points_cam0.empty()) w.points_cam0 = w.points_cam;
    const BilletFrame& F0 = *w.frame0;
    BilletFrame F1 = pr.frame;
    // The section under the camera at the refresh lies behind the flaw's by the travel since
    // the relocalization: on a twisted billet, turned against it about the billet's axis.
    // Tracking during the stroke: the section then under the chalk, the part of the flaw that
    // has passed it further behind the start.
    std::vector<double> rates;
    for (const auto& rate : {F0.turn_rad_per_m, F1.turn_rad_per_m})
      if (rate) rates.push_back(*rate);
    if (cfg.refresh_twist && !rates.empty()) {
      double rate = 0.0;
      for (double x : rates) rate += x;
      rate /= static_cast<double>(rates.size());
      const double start = r.detection.start_mm * 1e-3;
      const double passed =
          w.stage == Stage::kPressing ? std::clamp(past_now - (start + chalkOffset(r)), 0.0, r.detection.length_mm * 1e-3) : 0.0;
      const double behind_m = pr.past_m - w.frame0_past_m - passed;
      const Eigen::Matrix3d turn = Eigen::AngleAxisd(rate * behind_m, F1.R.col(1)).toRotationMatrix();
      F1.origin = F1.axis_point + turn * (F1.origin - F1.axis_point);
      F1.R = turn * F1.R;
      r.refresh_turn_deg = rate * behind_m * 180.0 / M_PI;
    } else if (cfg.refresh_twist) {
      r.refresh_note = "refresh without the twist: its rate was measured in neither frame";
    }
    std::vector<Eigen::Vector3d> moved;
    for (const Eigen::Vector3d& p : w.points_cam0) {
      const Eigen::Vector3d q = F0.R.transpose() * (p - F0.origin);
      moved.push_back(F1.origin + F1.R * q + cfg.chalk_offset_m * (F1.R.col(1) - F0.R.col(1)));
    }
    const Eigen::Vector3d shift = moved.front() - w.points_cam0.front();
    if (shift.norm() > cfg.refresh_max_shift_m) {
      // Not a billet's motion: a wrong fit. Keep the points as they are.
      std::ostringstream why;
      why << "no refresh: the measured motion (" << shift.norm() * 1e3 << " mm) is beyond "
          << cfg.refresh_max_shift_m * 1e3 << " mm";
      if (r.refreshes == 0) r.refresh_note = why.str();
      return;
    }
    w.points_cam = std::move(moved);
    w.points_frame_s = pr.exposure_s;
    r.refresh_shift_cam = shift;
    r.t_refresh_s = pr.exposure_s;
    ++r.refreshes;
    if (!r.targets_m.empty()) {
      r.targets_m.clear();
      for (const auto& p : w.points_cam) r.targets_m.push_back(cfg.cam3d_to_manip.apply(p));
      pressIn(r.targets_m);
      w.retarget = manipulator_owner == static_cast<int>(wi);
    }
  }

  void stepWork(double now, std::int64_t e2) {
    for (size_t wi = 0; wi < work.size(); ++wi) {
      Work& w = work[wi];
      FlawRecord& r = records[w.record];
      BilletTrack* b = billetByIndex(r.billet);
      if (!b || w.stage == Stage::kDone) continue;
      const auto past = pastCamera3d(*b, e2);
      if (w.stage == Stage::kWaitCapture && past) {
        const double at = w.capture_along_m[w.next_capture];
        if (*past >= at) {
          if (camera3d_busy) {
            if (*past > at + cfg.busy_capture_max_m) {
              // The camera was busy while the flaw passed: fall back on the static calibration.
              w.fallback_none = true;
              r.reason = "3D camera busy when the flaw passed";
              w.stage = Stage::kScheduled;
            }
          } else if (dev.camera3d->trigger() == hal::Status::kOk) {
            camera3d_busy = true;
            camera3d_owner = wi;
            w.capture_started_s = now;
            w.capture_past_m = *past;
            if (w.next_capture == 0) {
              r.t_capture_s = now;
              w.frame0_past_m = *past;
              // Deadline: the pen must start down when the start is pen_lead_s from the chalk.
              const double press_at = pressAt(r);
              r.t_deadline_s = now + (press_at - cfg.pen_lead_s * lineSpeed(*b) - *past) /
                                         std::max(1e-3, lineSpeed(*b));
            }
            w.stage = Stage::kCapturing;
          }
        }
      }
      if (w.stage == Stage::kCapturing) {
        auto f = dev.camera3d->fetch(0.0);
        if (f.ok()) {
          camera3d_busy = false;
          if (!cfg.sample_dir.empty()) {
            const std::string stem = "c3_flaw" + std::to_string(r.id) + "_" + std::to_string(w.next_capture);
            cv::Mat z16(f.value->height, f.value->width, CV_16UC1, f.value->depth.data());
            writeSample(true, {{stem + "_z16.png", &z16}, {stem + "_intensity.png", &f.value->intensity}});
          }
          const bool want_desc = cfg.mode == RelocMode::kDescriptor || cfg.mode == RelocMode::kFused ||
                                 cfg.mode == RelocMode::kLine;
          // Relocalization on a worker thread. Its result is usable once the CPU time it took
          // has passed on the clock (the latency model); meanwhile the loop goes on marking.
          const double x2d = r.detection.x2d_mm * 1e-3;
          const pipeline::Face face = r.detection.face;
          const auto& d2d = r.detection.descriptor;
          // The point at capture_along_m was this far past y_3d = 0 when the frame was exposed.
          const Exposure e = exposure(r, *f.value, w.capture_past_m, w.capture_started_s, now);
          w.capture_exposure_s = e.t_s;
          const double start_past_plane_m = e.past_m - w.capture_along_m[w.next_capture];
          if (w.next_capture == 0) {
            r.start_past_plane_m = start_past_plane_m;
            r.capture_speed_m_s = lineSpeed(*b);
            r.t_exposure_s = e.t_s;
            w.frame0_past_m = e.past_m;
            w.frame0_exposure_s = e.t_s;
          }
          auto fut = std::async(std::launch::async, [&, x2d, face, start_past_plane_m] {
            return relocalize(*f.value, face, x2d, w.next_capture == 0 ? d2d : std::nullopt,
                              want_desc && w.next_capture == 0, start_past_plane_m, cfg);
          });
          w.pending = fut.get();
          w.pending_ready_s = now + latencyFor(w.pending->cpu_ms);
          for (auto& l : w.pending->latencies) {
            r.latencies.push_back({l.step + (w.next_capture ? "_" + std::to_string(w.next_capture) : ""), l.ms});
          }
          r.latencies.push_back({"acquisition", (now - w.capture_started_s) * 1e3});
          w.stage = Stage::kRelocalizing;
        } else if (now - w.capture_started_s > cfg.acquisition_timeout_s) {
          camera3d_busy = false;
          w.fallback_none = true;
          r.reason = std::string("3D acquisition failed: ") + hal::toString(f.status) + " " + f.message;
          w.stage = Stage::kScheduled;
        }
      }
      if (w.stage == Stage::kRelocalizing && now >= w.pending_ready_s - 1e-9) {
        {
          const RelocOutput out = std::move(*w.pending);
          w.pending.reset();
          if (!out.ok) {
            w.fallback_none = true;
            r.reason = out.message;
            w.stage = Stage::kScheduled;
          } else {
            if (w.next_capture == 0) {
              r.p_proj_cam = out.p_proj;
              r.p_sif_cam = out.p_sif;
              r.descriptor_distance = out.descriptor_distance;
              if (out.fused.p_sif && out.along_axis) r.sif_along_m = out.fused.sif_along_m;
              // Eq. 6 is applied in modes fused and line only: the others record no branch.
              if (cfg.mode == RelocMode::kFused || cfg.mode == RelocMode::kLine) {
                r.fusion_branch = pipeline::toString(out.fused.branch);
              }
            }
            Eigen::Vector3d p = *out.p_proj;
            std::string method = "projection";
            if (cfg.mode == RelocMode::kDescriptor) {
              if (out.p_sif) {
                p = *out.p_sif;
                method = "descriptor";
              } else {
                r.reason = "descriptor found no match (Eq. 3 above h1): projection used";
              }
            } else if (cfg.mode == RelocMode::kFused || cfg.mode == RelocMode::kLine) {
              p = out.fused.point_cam_m;
              method = cfg.mode == RelocMode::kLine ? "line" : "fused";
            }
            // The point the calibration takes to the chalk: on y_3d = 0, as the press is timed by
            // the encoders for the start to reach the chalk.
            p += out.to_plane;
            if (w.next_capture == 0) {
              r.method = method;
              r.p_cam = p;
              w.frame0 = out.frame;
              // Tracking: this frame measured the billet too.
              if (cfg.refresh_track && cfg.pose_refresh && out.frame)
                shareFrame(w, {*out.frame, w.frame0_past_m, w.frame0_exposure_s, now});
            }
            w.points_cam.push_back(p);
            w.points_along_m.push_back(w.capture_along_m[w.next_capture]);
            ++w.next_capture;
            w.ready_s = now;
            w.stage = w.next_capture < w.capture_along_m.size() ? Stage::kWaitCapture : Stage::kComputing;
          }
        }
      }
      // Deadline: when the start is about to reach the chalk and the relocalized point is not
      // there yet, mark from the static calibration rather than not at all.
      if (past && (w.stage == Stage::kWaitCapture || w.stage == Stage::kCapturing ||
                   w.stage == Stage::kRelocalizing)) {
        const double press_at = pressAt(r);
        if (*past + cfg.pen_lead_s * lineSpeed(*b) + cfg.fallback_margin_m >= press_at) {
          if (w.stage == Stage::kCapturing && camera3d_owner == wi) camera3d_busy = false;
          w.fallback_none = true;
          r.late = true;
          r.reason = "relocalization not ready when the flaw reached the chalk";
          w.stage = Stage::kScheduled;
        }
      }
      if (w.stage == Stage::kComputing) {
        r.t_result_s = w.ready_s;
        if (r.t_result_s > r.t_deadline_s) {
          // Too late for the relocalized point: the static calibration's is all there is.
          r.late = true;
          w.fallback_none = true;
          std::ostringstream why;
          why << "relocalization late by " << (r.t_result_s - r.t_deadline_s) << " s";
          r.reason = why.str();
        }
        w.stage = Stage::kScheduled;
      }
    }
  }

  /// Target in M for a relocalized camera point, or the static calibration's for mode none.
  Eigen::Vector3d staticTarget(const FlawRecord& r) const {
    const StaticFaceCalibration& s = r.detection.face == pipeline::Face::kA ? cfg.static_a : cfg.static_b;
    return s.origin_m + r.detection.x2d_mm * 1e-3 * s.direction;
  }

  /// Hovering early: the next flaw in line, still being relocalized, gets the idle manipulator
  /// over its static target (known from the 2D detection alone), so that only the short
  /// correction is left when the 3D result comes, or nothing when it comes too late.
  void preposition() {
    const int n = nextInLine();
    if (n < 0) return;
    Work& w = work[static_cast<size_t>(n)];
    if (w.prepositioned || w.stage == Stage::kScheduled || w.stage == Stage::kPressing || w.stage == Stage::kDone) return;
    const auto st = dev.manipulator->state();
    if (!st.ok() || *st.value != hal::ManipulatorState::kIdle) return;
    std::vector<Eigen::Vector3d> t = {staticTarget(records[w.record])};
    pressIn(t);
    // Asked once: a refusal (outside the workspace, a fault) is the claim's to report, and a
    // real device is not sent the same refused move every tick.
    if (moveArm(t.front()) != hal::Status::kBusy) w.prepositioned = true;
  }

  /// The flaw that reaches the chalk next among those not done: only it may claim the chalk.
  int nextInLine() const {
    int best = -1;
    for (size_t i = 0; i < work.size(); ++i) {
      if (work[i].stage == Stage::kDone) continue;
      const FlawRecord& r = records[work[i].record];
      if (best < 0) {
        best = static_cast<int>(i);
        continue;
      }
      const FlawRecord& b = records[work[static_cast<size_t>(best)].record];
      if (r.billet < b.billet || (r.billet == b.billet && r.detection.start_mm < b.detection.start_mm)) {
        best = static_cast<int>(i);
      }
    }
    return best;
  }

  /// The pen is commanded at its due time, not at the first tick past it (a tick is 10 mm of
  /// travel at 2 m/s): stepMarking asks to be woken then (pen_wake_s), and takes an event due
  /// within kPenSlackS as due: a clock that wakes on its own grid (the twin's 1 ms physics step)
  /// serves it from kPenSlackS early to the rest of a step late.
  static constexpr double kPenSlackS = 0.5e-3;
  /// A pen due while the arm still moves to its target: looked at again this much later.
  static constexpr double kMoveRecheckS = 1.0e-3;
  double pen_wake_s = std::numeric_limits<double>::infinity();
  /// Asks to be woken `s_from_now` from `now` for a pen event (a first wake, kPenSlackS early).
  void wakeForPen(double now, double s_from_now) {
    if (s_from_now > kPenSlackS) pen_wake_s = std::min(pen_wake_s, now + s_from_now - kPenSlackS);
  }

  void stepMarking(double now, std::int64_t e2) {
    pen_wake_s = std::numeric_limits<double>::infinity();
    if (cfg.preposition && cfg.static_calibrated && manipulator_owner < 0) preposition();
    // The manipulator serves one flaw at a time, in order of arrival at the chalk.
    const int next = manipulator_owner >= 0 ? manipulator_owner : nextInLine();
    for (size_t wi = 0; wi < work.size(); ++wi) {
      Work& w = work[wi];
      FlawRecord& r = records[w.record];
      if (w.stage != Stage::kScheduled && w.stage != Stage::kPressing) continue;
      if (static_cast<int>(wi) != next) continue;
      BilletTrack* b = billetByIndex(r.billet);
      if (!b) continue;
      const auto past = pastCamera3d(*b, e2);
      const double start = r.detection.start_mm * 1e-3, end = start + r.detection.length_mm * 1e-3;
      if (w.stage == Stage::kScheduled) {
        if (manipulator_owner >= 0 && manipulator_owner != static_cast<int>(wi)) continue;
        if (manipulator_owner < 0 && w.fallback_none && !cfg.static_calibrated) {
          unmark(w, (r.reason.empty() ? std::string("no 3D result") : r.reason) +
                        "; no static 2D camera calibration to fall back on");
          continue;
        }
        if (manipulator_owner < 0) {
          // Claim the manipulator unless another claimed flaw's stroke overlaps this one.
          manipulator_owner = static_cast<int>(wi);
          r.targets_m.clear();
          if (w.fallback_none || cfg.mode == RelocMode::kNone) {
            r.targets_m.push_back(staticTarget(r));
            if (cfg.mode != RelocMode::kNone) r.method = "none";
          } else {
            for (const auto& p : w.points_cam) r.targets_m.push_back(cfg.cam3d_to_manip.apply(p));
          }
          pressIn(r.targets_m);
          // Over its static target already (prepositioned): nothing to move.
          const auto arm = dev.manipulator->state();
          const bool there = arm_target_m && *arm_target_m == r.targets_m.front() && arm.ok() &&
                             *arm.value != hal::ManipulatorState::kFault;
          const hal::Status s = there ? hal::Status::kOk : moveArm(r.targets_m.front());
          if (s == hal::Status::kOk) r.commanded.push_back({now, r.targets_m.front(), w.points_frame_s});
          if (s == hal::Status::kBusy) {
            // Still finishing the last move: try again next tick, while there is time.
            manipulator_owner = -1;
            const double press_at = pressAt(r);
            if (past && *past + cfg.pen_lead_s * lineSpeed(*b) >= press_at + cfg.overdraw_m) {
              unmark(w, "manipulator still busy with the previous move when the flaw reached the chalk");
            }
            continue;
          }
          if (s != hal::Status::kOk) {
            manipulator_owner = -1;
            std::ostringstream why;
            const Eigen::Vector3d& t = r.targets_m.front();
            why << "manipulator refused the move to (" << t.x() * 1e3 << ", " << t.y() * 1e3 << ", " << t.z() * 1e3
                << ") mm in M: " << hal::toString(s);
            const auto st = dev.manipulator->state();
            if (!st.message.empty()) why << " (" << st.message << ")";
            unmark(w, why.str());
            continue;
          }
        }
        if (!past) continue;
        const double press_at = pressAt(r);
        const double lead_m = cfg.pen_lead_s * lineSpeed(*b);
        if (const double due_s = (press_at - lead_m - *past) / std::max(1e-3, lineSpeed(*b)); due_s > kPenSlackS) {
          wakeForPen(now, due_s);
        } else {
          if (*past > end + chalkOffset(*b)) {
            manipulator_owner = -1;
            unmark(w, "the flaw passed the chalk before the manipulator was ready");
            continue;
          }
          // The pen goes down over the flaw, never on the way to it: while the hover move runs,
          // wait (the start's lateness is judged when the chalk can land).
          if (const auto st = dev.manipulator->state(); st.ok() && *st.value == hal::ManipulatorState::kMoving) {
            wakeForPen(now, kMoveRecheckS);  // down as soon as the move ends, not at the next tick
            continue;
          }
          // Where the chalk would touch down: the billet moves on while the pen goes down.
          if (const double late_m = *past + lead_m - (start + chalkOffset(*b)); late_m > cfg.max_late_start_m) {
            // A chalk begun in mid-flaw would hide where the flaw starts (and a line detected
            // along the whole billet would hold the chalk from every flaw behind it).
            manipulator_owner = -1;
            std::ostringstream why;
            why << "the flaw's start passed the chalk " << std::lround(late_m * 1e3)
                << " mm before the manipulator was ready";
            unmark(w, why.str());
            continue;
          }
          if (r.t_result_s > 0 && r.t_result_s > now) r.late = true;
          dev.manipulator->penDown();
          // The chalk's holder is read from where the chalk lands (a late start lands in the flaw).
          w.chalk_from_m = std::max(start, *past + lead_m - chalkOffset(*b));
          w.pen_down = true;
          r.t_press_s = now;
          w.stage = Stage::kPressing;
        }
      }
      if (w.stage == Stage::kPressing && past) {
        if (r.targets_m.size() > 1 && w.points_along_m.size() == r.targets_m.size()) {
          // Mode line: follow the measured line between the relocalized points.
          const double along = *past - chalkOffset(*b);
          size_t i = 0;
          while (i + 2 < w.points_along_m.size() && along > w.points_along_m[i + 1]) ++i;
          const double a0 = w.points_along_m[i], a1 = w.points_along_m[i + 1];
          const double t = std::clamp((along - a0) / std::max(1e-6, a1 - a0), 0.0, 1.0);
          const Eigen::Vector3d target = (1 - t) * r.targets_m[i] + t * r.targets_m[i + 1];
          auto st = dev.manipulator->state();
          if (st.ok() && *st.value == hal::ManipulatorState::kIdle) {
            moveArm(target);
          }
        }
        if (const double along = *past - chalkOffset(*b); along >= w.chalk_from_m && along <= end) {
          if (const double c = readChalk(r); c > 0.0) w.chalk_compression_last_m = c;
        }
        // The chalk leaves the surface once the retracting tip has taken up the holder's
        // compression: lift_lead_s at the press depth, scaled by the compression the holder last
        // read (a billet riding lower than its target leaves the chalk sooner). Without a reading
        // the lift is not led: the line may end a little late, never early.
        double lift_lead_s = 0.0;
        if (w.chalk_compression_last_m > 0.0 && cfg.press_depth_m > 0.0)
          lift_lead_s = cfg.lift_lead_s * std::min(w.chalk_compression_last_m / cfg.press_depth_m, kMaxLiftLeadScale);
        const double lift_at = end + chalkOffset(*b) + cfg.overdraw_m - lift_lead_s * lineSpeed(*b);
        if (const double due_s = (lift_at - *past) / std::max(1e-3, lineSpeed(*b)); due_s > kPenSlackS) {
          wakeForPen(now, due_s);
        } else {
          dev.manipulator->penUp();
          r.t_lift_s = now;
          r.e1_per_e2 = b->e1_per_e2;
          if (cfg.e1_scale_from_e2) r.e1_scale_note = e1ScaleNote(*b);
          manipulator_owner = -1;
          if (const std::string miss = judgeStroke(r); !miss.empty()) {
            unmark(w, miss);
            continue;
          }
          bool fallback = w.fallback_none || (cfg.mode == RelocMode::kDescriptor && !r.p_sif_cam);
          if (b->e2_tail) {
            // Part of the stroke placed by the line speed, not by an encoder: a degraded tracking.
            fallback = true;
            std::ostringstream why;
            why << std::fixed << std::setprecision(0) << "the billet's tail left encoder E2 "
                << (*past - pastCamera3dAtTail(*b)) * 1e3
                << " mm before the stroke ended: tracked from there by the line speed ("
                << std::setprecision(3) << b->e2_tail_speed_m_s << " m/s)";
            r.reason = r.reason.empty() ? why.str() : r.reason + "; " + why.str();
          }
          r.outcome = fallback ? Outcome::kMarkedFallback : Outcome::kMarked;
          w.stage = Stage::kDone;
        }
      }
    }
  }

  /// The manipulator answered kUnsupported once: it has no chalk holder sensor (not asked again).
  bool chalk_unsupported = false;
  std::string chalk_unsupported_why;

  /// The last move the manipulator accepted (a target already reached is not sent again: a
  /// real arm would make a small move of its repeatability, with its acceleration and settling).
  std::optional<Eigen::Vector3d> arm_target_m;
  hal::Status moveArm(const Eigen::Vector3d& target_m) {
    const hal::Status s = dev.manipulator->moveTo(target_m, cfg.move_speed_m_s);
    arm_target_m = s == hal::Status::kOk ? std::optional<Eigen::Vector3d>(target_m) : std::nullopt;
    return s;
  }

  /// The holder's compression scales the lift lead up to this (its travel is about 4 press depths).
  static constexpr double kMaxLiftLeadScale = 4.0;

  /// One reading of the chalk holder into the flaw's counts; its compression when the chalk is
  /// on the surface, else 0.
  double readChalk(FlawRecord& r) {
    if (chalk_unsupported) return 0.0;
    const auto c = dev.manipulator->chalk();
    if (c.status == hal::Status::kUnsupported) {
      chalk_unsupported = true;
      chalk_unsupported_why = c.message.empty() ? "the manipulator has no chalk holder sensor" : c.message;
      return 0.0;
    }
    if (!c.ok()) {
      if (r.chalk_read_failures++ == 0) r.chalk_note = std::string("chalk holder: ") + hal::toString(c.status) +
                                                        (c.message.empty() ? "" : " (" + c.message + ")");
      return 0.0;
    }
    ++r.chalk_readings;
    const double x = c.value->compression_m;
    if (x >= cfg.chalk_contact_min_m) {
      r.chalk_compression_min_m = r.chalk_touching == 0 ? x : std::min(r.chalk_compression_min_m, x);
      r.chalk_compression_max_m = r.chalk_touching == 0 ? x : std::max(r.chalk_compression_max_m, x);
      r.chalk_compression_sum_m += x;
      ++r.chalk_touching;
    }
    if (c.value->bottomed_out) ++r.chalk_bottomed;
    return x >= cfg.chalk_contact_min_m ? x : 0.0;
  }

  /// After the stroke, from the holder's readings: why the chalk did not draw it (it was off the
  /// surface), or "". Raises the alarms for a holder that bottomed out or could not be read
  /// (those leave the flaw as marked), and notes a manipulator without the sensor.
  std::string judgeStroke(FlawRecord& r) {
    if (chalk_unsupported && r.chalk_readings == 0 && r.chalk_read_failures == 0) {
      r.chalk_note = "not measured: " + chalk_unsupported_why;
      return {};
    }
    const int asked = r.chalk_readings + r.chalk_read_failures;
    if (r.chalk_read_failures > 0) {
      std::ostringstream a;
      a << "flaw " << r.id << ": the chalk holder could not be read " << r.chalk_read_failures << " of " << asked
        << " times during its stroke: " << r.chalk_note;
      alarms.push_back(a.str());
    }
    if (r.chalk_bottomed > 0) {
      std::ostringstream a;
      a << "flaw " << r.id << ": the chalk holder bottomed out on " << r.chalk_bottomed << " of " << r.chalk_readings
        << " readings (the chalk may be broken)";
      alarms.push_back(a.str());
    }
    if (r.chalk_readings == 0) return {};
    const double on = static_cast<double>(r.chalk_touching) / r.chalk_readings;
    if (on >= cfg.chalk_min_contact_fraction) return {};
    std::ostringstream why;
    why << "the chalk was on the surface for " << r.chalk_touching << " of " << r.chalk_readings
        << " readings of its holder while the flaw passed under it (at least "
        << std::lround(cfg.chalk_min_contact_fraction * 100) << "% needed)";
    return why.str();
  }

  double last_e2_t = 0.0;
  std::int64_t last_e2 = 0;
  double speed_m_s = 0.2;
  /// The line speed (E2's, measured in updateSpeed) in E1's units on billet b (pastCamera3d's), m/s.
  double lineSpeed(const BilletTrack& b) const { return b.e1_per_e2 * speed_m_s; }

  /// When a 3D frame triggered at trigger_s was exposed (its timestamp: a real camera exposes
  /// some time after a software trigger), and how far the head of r's billet was past the 3D
  /// camera then: past_at_trigger carried on at the line's speed. A timestamp after the fetch
  /// (now), or well before the trigger, cannot be the exposure: the trigger's is taken, and that
  /// is a frame problem, said once.
  struct Exposure {
    double t_s = 0.0, past_m = 0.0;
  };
  Exposure exposure(const FlawRecord& r, const hal::Frame3D& f, double past_at_trigger, double trigger_s, double now) {
    const BilletTrack* b = billetByIndex(r.billet);
    const double dt = f.timestamp_s - trigger_s;
    const bool after_fetch = f.timestamp_s > now + 1e-9, before_trigger = dt < -cfg.tick_s;
    if ((after_fetch || before_trigger || !std::isfinite(dt)) && !said_3d_timestamp) {
      std::ostringstream m;
      m << std::fixed << std::setprecision(1) << "camera " << dev.camera3d->name() << ": a frame stamped "
        << (after_fetch ? (f.timestamp_s - now) * 1e3 : -dt * 1e3) << " ms "
        << (after_fetch ? "after it was fetched (is its exposure_delay_ms longer than its acquisition?)"
                        : "before its trigger (is it on the line's clock?)")
        << ": its flaws are placed as exposed at the trigger (said once)";
      frame_problems.push_back(m.str());
      said_3d_timestamp = true;
    }
    if (!b || !(dt > 0.0) || after_fetch) return {trigger_s, past_at_trigger};
    return {f.timestamp_s, past_at_trigger + lineSpeed(*b) * dt};
  }

  void updateSpeed(double now, std::int64_t e2) {
    // No billet under E2 once a tail has left it (between billets, after the last): its count
    // stands still, the line does not; the speed measured last holds.
    if (!eye_camera3d && a_tail_left_e2 && last_e2_t > 0.0) {
      last_e2_t = now;
      last_e2 = e2;
      return;
    }
    if (now - last_e2_t >= 0.1) {
      if (last_e2_t > 0.0) speed_m_s = static_cast<double>(e2 - last_e2) / cpmE2() / (now - last_e2_t);
      last_e2_t = now;
      last_e2 = e2;
    }
  }

  /// Claims of the chalk: a flaw whose stroke overlaps one already claimed stays unmarked.
  void resolveConflicts() {
    for (size_t i = 0; i < work.size(); ++i) {
      Work& wi = work[i];
      if (wi.stage == Stage::kDone || wi.stage == Stage::kPressing ||
          static_cast<int>(i) == manipulator_owner) {
        continue;
      }
      const FlawRecord& ri = records[wi.record];
      for (size_t j = 0; j < i; ++j) {
        const Work& wj = work[j];
        const FlawRecord& rj = records[wj.record];
        if (rj.billet != ri.billet) continue;
        if (rj.outcome == Outcome::kUnmarked && wj.stage == Stage::kDone) continue;
        const double a0 = ri.detection.start_mm * 1e-3 - cfg.overdraw_m;
        const double a1 = (ri.detection.start_mm + ri.detection.length_mm) * 1e-3 + cfg.overdraw_m;
        const double b0 = rj.detection.start_mm * 1e-3 - cfg.overdraw_m;
        const double b1 = (rj.detection.start_mm + rj.detection.length_mm) * 1e-3 + cfg.overdraw_m;
        // The chalk also needs time to move between two strokes.
        const double gap = cfg.stroke_gap_m;
        if (a0 < b1 + gap && b0 < a1 + gap) {
          // The earlier start keeps the chalk; on a tie the longer flaw.
          const bool j_first = b0 < a0 || (b0 == a0 && rj.detection.length_mm >= ri.detection.length_mm);
          if (j_first) {
            unmark(wi, "one chalk: flaw " + std::to_string(rj.id) + " on face " +
                           pipeline::toString(rj.detection.face) + " overlaps it and was marked instead");
            break;
          }
        }
      }
    }
  }
};

LineController::LineController(ControllerConfig config, LineDevices devices)
    : impl_(std::make_unique<Impl>()) {
  impl_->cfg = std::move(config);
  impl_->dev = devices;
}
LineController::~LineController() = default;

std::string LineController::run(double t_end_s) { return run(t_end_s, {}); }

std::string LineController::run(double t_end_s, const std::function<bool()>& done) {
  Impl& m = *impl_;
  const std::string err = m.cfg.validate();
  if (!err.empty()) return err;
  if (!m.dev.clock || !m.dev.camera_a || !m.dev.camera_b || !m.dev.camera3d || !m.dev.e1 ||
      !m.dev.e2 || !m.dev.manipulator || !m.dev.io) {
    return "a device is missing";
  }
  for (hal::Device* d : std::initializer_list<hal::Device*>{m.dev.camera_a, m.dev.camera_b, m.dev.camera3d,
                                                            m.dev.e1, m.dev.e2, m.dev.manipulator, m.dev.io}) {
    hal::Status st = d->open();
    const char* step = "opened";
    if (st == hal::Status::kOk) {
      st = d->start();
      step = "started";
    }
    if (st != hal::Status::kOk) {
      // A backend's message may start with the device's name already: it is said once.
      std::string why = d->lastError();
      const std::string own = d->name() + ": ";
      if (why.rfind(own, 0) == 0) why = why.substr(own.size());
      return "device " + d->name() + " could not be " + step + ": " + hal::toString(st) + (why.empty() ? "" : ": " + why);
    }
  }
  while (m.dev.clock->nowS() < t_end_s && !(done && done())) {
    const double now = m.dev.clock->nowS();
    m.tick_now_s = now;
    m.pollDetection(now);
    m.poll3dStation(now);
    m.resolveConflicts();
    const auto e2 = m.readCount(m.dev.e2);
    if (e2) {
      m.updateSpeed(now, *e2);
      m.measureE1Scale(m.e1_tick, *e2);
      m.stepWork(now, *e2);
      m.stepRefresh(now, *e2);
      m.stepMarking(m.dev.clock->nowS(), *e2);
    }
    // A pen event due before the next tick is served at its time: E2 read, the marking stepped.
    const double next_tick = now + m.cfg.tick_s;
    for (int k = 0; k < 4 && m.pen_wake_s < next_tick && m.dev.clock->nowS() < t_end_s; ++k) {
      m.dev.clock->waitUntil(std::max(m.dev.clock->nowS(), m.pen_wake_s));
      m.pen_wake_s = std::numeric_limits<double>::infinity();
      if (const auto e2w = m.readCount(m.dev.e2)) m.stepMarking(m.dev.clock->nowS(), *e2w);
    }
    m.pen_wake_s = std::numeric_limits<double>::infinity();
    m.dev.clock->waitUntil(std::max(m.dev.clock->nowS(), next_tick));
  }
  // Settle: whatever is still open is reported, never dropped.
  for (auto [e, w] : {std::pair{m.dev.e1, &m.reads_e1}, std::pair{m.dev.e2, &m.reads_e2}}) {
    if (w->failed > 0) m.alarms.push_back(Impl::readsFailed(e, *w, "had not answered again by the end of the run, after"));
  }
  for (auto& b : m.billets) m.finishDetectors(b);
  for (auto& w : m.work) {
    if (w.stage == Stage::kDone) continue;
    if (w.pen_down) m.dev.manipulator->penUp();
    m.unmark(w, "the run ended before the flaw was marked");
  }
  return {};
}

const std::vector<FlawRecord>& LineController::flaws() const { return impl_->records; }

namespace {
/// The median (the mean of the middle two of an even count); NaN for none.
double median(std::vector<double> v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}
}  // namespace

DescriptorAlong descriptorAlong(const std::vector<const FlawRecord*>& records) {
  std::vector<double> along_mm, exposure_ms;
  for (const FlawRecord* r : records) {
    if (!r || !r->sif_along_m || !std::isfinite(*r->sif_along_m)) continue;
    along_mm.push_back(*r->sif_along_m * 1e3);
    if (r->capture_speed_m_s > 1e-6) exposure_ms.push_back(-*r->sif_along_m / r->capture_speed_m_s * 1e3);
  }
  DescriptorAlong a;
  a.matches = static_cast<int>(along_mm.size());
  a.median_mm = median(along_mm);
  a.exposure_ms = median(exposure_ms);
  return a;
}

const std::vector<std::string>& LineController::alarms() const { return impl_->alarms; }
const std::vector<std::string>& LineController::frameProblems() const { return impl_->frame_problems; }
const SampleLog& LineController::samples() const { return impl_->sample_log; }

std::vector<RejectedCandidate> LineController::rejectedCandidates() const {
  std::vector<RejectedCandidate> out;
  for (const BilletTrack& b : impl_->billets) {
    for (auto [d, face] : {std::pair{b.det_a.get(), pipeline::Face::kA}, std::pair{b.det_b.get(), pipeline::Face::kB}}) {
      if (!d) continue;
      for (const pipeline::RejectedLine& l : d->rejected()) out.push_back({b.index, face, l});
    }
  }
  return out;
}

}  // namespace billetmark::line

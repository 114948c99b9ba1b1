#pragma once
// The `sim` backend of every device: the twin (sim::Twin, Bullet) and its sensors
// (render::Renderer, OSMesa) behind the HAL interfaces, on a clock that advances the physics.
//
// - Clock: virtual time; waitUntil steps the physics.
// - Camera2D A/B: a frame every trigger_every_mm of E1's travel, rendered at that instant, the
//   E1 count latched with it; the count restarts, and a frame is taken, when the detection eye
//   sees a head (trigger_from_head).
// - Camera3D: trigger() freezes the scene at exposure (camera3d_exposure_delay_s after it);
//   fetch() returns it rendered once acquisition_s has passed since the trigger (structured light
//   takes 0.5-1 s), stamped with the exposure's time and E2 count.
// - Encoders: the twin's 32-bit counters, unwrapped to 64 bits; each latches its count at the
//   edges of its station's photo-eye (latch_eyes).
// - Manipulator: the twin's robot in its own frame M.
// - IoBus: photo-eyes at the detection station (the 2D cameras' row 0), under the 3D camera
//   (its plane y_3d = 0) and at the chalk.

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "hal/devices.hpp"
#include "render/depth_camera.hpp"
#include "render/mt_camera.hpp"
#include "render/scene_state.hpp"
#include "sim/twin.hpp"
#include "sim/twin_config.hpp"

namespace billetmark::hal {

struct SimLineConfig {
  sim::TwinConfig twin;
  render::LineLayout layout;                  ///< what the renderer draws of the line
  render::MtCameraConfig camera_a = render::defaultMtCamera(sim::BilletFace::kA);
  render::MtCameraConfig camera_b = render::defaultMtCamera(sim::BilletFace::kB);
  render::DepthCameraConfig camera3d = render::defaultDepthCamera();
  render::MtSurface mt_surface;               ///< false indications on every billet
  render::WetPatches wet;                     ///< cleaning leftovers on every billet
  double trigger_every_mm = 100.0;            ///< 2D frames every this much of E1's travel
  /// The trigger's count of E1's travel restarts when the detection eye sees a head, with a frame
  /// there: the first frame shows the head at its row 0. Without it the count runs on from the
  /// billet before (E1 stands still in the gap), and the first frame may come up to
  /// trigger_every_mm later, the head's first stretch in no frame.
  bool trigger_from_head = true;
  /// E1's wheel stands at the detection photo-eye (the 2D cameras' row 0), whatever
  /// twin.encoders[0].y_m says: it leaves a billet as the eye sees its tail, so E1 counts the
  /// whole billet between the eye's edges, and the frames run on until the tail is at row 0 (the
  /// frames reach upstream of it). A wheel further upstream stops while the last stretch of the
  /// billet is still to pass the cameras.
  bool e1_at_detection_eye = true;
  /// E1 latches its count at the detection eye's edges and E2 at the 3D camera's eye's
  /// (Encoder::latch), at the physics step of the edge; else the encoders latch nothing.
  bool latch_eyes = true;
  double acquisition_s = 0.7;                 ///< 3D acquisition time
  /// The 3D frame shows the line this long after its trigger (a real camera's latency from a
  /// software trigger to its exposure), within acquisition_s.
  double camera3d_exposure_delay_s = 0.0;
  /// The 3D frame is stamped with its exposure's time (else with its trigger's, as a plant
  /// camera whose delay the site file does not give: to rehearse measuring it).
  bool camera3d_stamps_exposure = true;
  bool camera3d_fails = false;                ///< sensor dropout: every 3D fetch fails
  double camera3d_fail_probability = 0.0;     ///< ... or this share of them
  double camera2d_drop_probability = 0.0;     ///< share of 2D frames lost (blank)
  bool chalk_sensor = true;                   ///< the chalk holder has a travel sensor (else
                                              ///< Manipulator::chalk() is unsupported)
  double chalk_sensor_fail_probability = 0.0;  ///< share of its readings that time out
  double truth_history_every_s = 0.005;       ///< billet poses kept for audits every this, s
  std::string validate() const;
};

/// What the MT camera sees of a face, derived from its pose: where row 0 meets the face (the
/// detection photo-eye), the column of the face's reference edge, mm per pixel.
struct MtCameraGeometry {
  double row0_y_m = 0.0;
  double x_origin_px = 0.0;
  double mm_per_px = 0.1;
  bool flip_columns = false;
};
MtCameraGeometry mtCameraGeometry(const render::MtCameraConfig& camera, sim::BilletFace face,
                                  const render::LineLayout& layout);

class SimLine {
 public:
  /// billetPoseAt keeps a billet's poses while any of it is within this of the 3D camera, the
  /// chalk or between, m.
  static constexpr double kAuditMarginM = 3.0;

  SimLine(SimLineConfig config, std::uint64_t seed);
  ~SimLine();
  SimLine(const SimLine&) = delete;
  SimLine& operator=(const SimLine&) = delete;

  sim::Twin& twin();
  const SimLineConfig& config() const;
  /// The scene as the sensors would see it now.
  render::SceneState scene() const;
  /// Renders a 3D frame of the scene now (for calibration and samples).
  render::DepthCapture capture3d(std::uint64_t seed);
  render::MtImage capture2d(sim::BilletFace face, std::uint64_t seed);
  /// Chalk strokes drawn into the scene besides the twin's own (calibration dots moved with
  /// a billet, see the calibration procedure).
  void addChalk(int billet, const sim::ChalkStroke& stroke);

  Clock& clock();
  Camera2D& cameraA();
  Camera2D& cameraB();
  Camera3D& camera3d();
  Encoder& e1();
  Encoder& e2();
  Manipulator& manipulator();
  IoBus& io();
  /// Ground truth for audits, never read by the controller: billet `billet`'s pose (T_world_B)
  /// at time t_s, interpolated in the history kept every truth_history_every_s while any of the
  /// billet is within kAuditMarginM of the 3D camera, the chalk or between; nullopt outside that.
  std::optional<Eigen::Isometry3d> billetPoseAt(int billet, double t_s) const;
  /// Drops billet `billet`'s pose history (its audit is done): billetPoseAt has none of it after.
  void forgetPoses(int billet);
  /// Time spent rendering, s of wall time (for the report).
  double renderSeconds() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace billetmark::hal

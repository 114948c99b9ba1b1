#include "hal/sim_line.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <random>
#include <sstream>

#include "render/renderer.hpp"

namespace billetmark::hal {
namespace {

constexpr double kPi = 3.14159265358979323846;

double countsPerMm(const sim::EncoderConfig& e) {
  return e.pulses_per_revolution * e.counts_per_pulse / (kPi * e.wheel_diameter_m * 1000.0);
}

cv::Mat toMat(const render::MtImage& img) {
  if (img.format == render::PixelFormat::kMono8) {
    return cv::Mat(img.height, img.width, CV_8UC1, const_cast<std::uint8_t*>(img.mono8.data())).clone();
  }
  return cv::Mat(img.height, img.width, CV_16UC1, const_cast<std::uint16_t*>(img.mono16.data())).clone();
}

}  // namespace

std::string SimLineConfig::validate() const {
  std::ostringstream s;
  const std::string t = twin.validate();
  if (!t.empty()) s << t << "; ";
  for (const auto* c : {&camera_a, &camera_b}) {
    const std::string e = c->validate();
    if (!e.empty()) s << e << "; ";
  }
  const std::string d = camera3d.validate();
  if (!d.empty()) s << d << "; ";
  if (!(trigger_every_mm > 0.0)) s << "sensors.trigger_every_mm must be > 0; ";
  if (!(acquisition_s >= 0.0)) s << "sensors.acquisition_s must be >= 0; ";
  if (!(camera3d_exposure_delay_s >= 0.0 && camera3d_exposure_delay_s <= acquisition_s)) {
    s << "sensors.camera3d_exposure_delay_ms must be >= 0 and at most the acquisition time (sensors.acquisition_ms); ";
  }
  if (!(truth_history_every_s > 0.0)) s << "sensors.truth_history_every_s must be > 0; ";
  if (!(camera3d_fail_probability >= 0.0 && camera3d_fail_probability <= 1.0)) {
    s << "sensors.camera3d_fail_probability must be in [0, 1]; ";
  }
  if (!(chalk_sensor_fail_probability >= 0.0 && chalk_sensor_fail_probability <= 1.0)) {
    s << "sensors.chalk_sensor_fail_probability must be in [0, 1]; ";
  }
  if (!(camera2d_drop_probability >= 0.0 && camera2d_drop_probability <= 1.0)) {
    s << "sensors.camera2d_drop_probability must be in [0, 1]; ";
  }
  if (twin.encoders.size() < 2) s << "twin.encoders: E1 and E2 are needed; ";
  std::string out = s.str();
  if (!out.empty()) out.resize(out.size() - 2);
  return out;
}

MtCameraGeometry mtCameraGeometry(const render::MtCameraConfig& cam, sim::BilletFace face,
                                  const render::LineLayout& layout) {
  // The nominal billet at the station: the face's reference edge and its direction across.
  sim::BilletGeometry g;
  g.width_m = layout.billet_width_m;
  const Eigen::Isometry3d T_wb = render::nominalBilletPose(layout, layout.mt_station_y_m + 1.0);
  const Eigen::Isometry3d T_cw = cam.T_world_camera.inverse();
  const double along = 1.0 - 0.0;  // the point of the face under the optical axis is ~1 m behind
  auto project = [&](const Eigen::Vector3d& p_w) {
    const Eigen::Vector3d p = T_cw * p_w;
    return Eigen::Vector2d(cam.intrinsics.fx_px * p.x() / p.z() + cam.intrinsics.cx_px,
                           cam.intrinsics.fy_px * p.y() / p.z() + cam.intrinsics.cy_px);
  };
  const Eigen::Vector3d e0 = T_wb * sim::facePointStraight(g, face, 0.0, along);
  const Eigen::Vector3d e1 = T_wb * sim::facePointStraight(g, face, g.width_m, along);
  const Eigen::Vector2d u0 = project(e0), u1 = project(e1);
  MtCameraGeometry out;
  out.mm_per_px = g.width_m * 1e3 / std::abs(u1.x() - u0.x());
  out.x_origin_px = u0.x();
  out.flip_columns = u1.x() < u0.x();
  // Row 0 on the face: the ray of (cx, 0) cut with the face plane.
  const Eigen::Vector3d n_w = T_wb.linear() * sim::faceNormalStraight(face);
  const Eigen::Vector3d ray_c((cam.intrinsics.cx_px - cam.intrinsics.cx_px) / cam.intrinsics.fx_px,
                              (0.0 - cam.intrinsics.cy_px) / cam.intrinsics.fy_px, 1.0);
  const Eigen::Vector3d o = cam.T_world_camera.translation();
  const Eigen::Vector3d d = cam.T_world_camera.linear() * ray_c;
  const double t = n_w.dot(e0 - o) / n_w.dot(d);
  out.row0_y_m = (o + t * d).y();
  return out;
}


namespace {

/// The life cycle every sim device shares: open, start, and the checks calls make against them.
template <typename Interface>
struct SimLifecycle : Interface {
  explicit SimLifecycle(std::string n) : dev_name(std::move(n)) {}
  std::string dev_name;
  bool open_ = false, started_ = false;
  const std::string& name() const override { return dev_name; }
  Status open() override {
    open_ = true;
    return Status::kOk;
  }
  Status close() override {
    open_ = started_ = false;
    return Status::kOk;
  }
  Status start() override {
    if (!open_) return Status::kNotOpen;
    started_ = true;
    return Status::kOk;
  }
  Status stop() override {
    started_ = false;
    return Status::kOk;
  }
  Status check() const {
    if (!open_) return Status::kNotOpen;
    if (!started_) return Status::kNotStarted;
    return Status::kOk;
  }
};

}  // namespace

struct SimLine::Impl {
  SimLineConfig cfg;
  std::uint64_t seed;
  sim::Twin twin;
  /// The renderer of the calling thread (render::threadRenderer()): its context and programs
  /// outlive this line, so the next trial on the thread does not compile them again.
  static render::Renderer& renderer() { return render::threadRenderer(); }
  double render_s = 0.0;
  std::vector<std::vector<sim::ChalkStroke>> extra_chalk;
  std::mt19937_64 fault_rng;  ///< the 3D camera's failures
  std::mt19937_64 drop_rng;   ///< the 2D frames lost (its own: more frames move nothing else)
  std::mt19937_64 chalk_rng;  ///< the chalk sensor's failures (its own, so nothing else moves)
  MtCameraGeometry geom_a, geom_b;
  double eye_y = 0.0;  ///< the detection photo-eye's station (detectionEyeY), m

  // ---- clock ----
  struct ClockImpl : Clock {
    Impl* m;
    double nowS() const override { return m->twin.timeS(); }
    void waitUntil(double t) override {
      while (m->twin.timeS() < t - 1e-12) {
        m->twin.step();
        m->afterStep();
      }
    }
  } clock;

  // ---- 2D cameras ----
  struct Cam2D : SimLifecycle<Camera2D> {
    Cam2D() : SimLifecycle<Camera2D>("camera") {}
    Impl* m;
    sim::BilletFace face;
    Trigger2D trigger;
    std::deque<Frame2D> queue;
    render::MtImage rendered;  ///< reused from frame to frame (no fresh 2 MB buffer per frame)
    std::uint64_t next_id = 1;
    bool pending_software = false;
    Status setTrigger(const Trigger2D& t) override {
      if (t.mode == Trigger2D::Mode::kEveryMm && !(t.every_mm > 0.0)) return Status::kInvalidArgument;
      trigger = t;
      return Status::kOk;
    }
    Status softwareTrigger() override {
      const Status s = check();
      if (s != Status::kOk) return s;
      pending_software = true;
      return Status::kOk;
    }
    Result<Frame2D> grab(double timeout_s) override {
      const Status s = check();
      if (s != Status::kOk) return Result<Frame2D>::failure(s, "camera not running");
      if (queue.empty() && timeout_s > 0) m->clock.waitUntil(m->twin.timeS() + timeout_s);
      if (queue.empty()) return Result<Frame2D>::failure(Status::kTimeout, "no frame");
      Frame2D f = std::move(queue.front());
      queue.pop_front();
      return Result<Frame2D>::success(std::move(f));
    }
  };
  Cam2D cam_a, cam_b;
  CounterUnwrapper trig_unwrap;
  std::int64_t last_trigger_count = 0;
  bool trigger_primed = false;
  bool last_eye_detection = false;  ///< the detection eye saw a billet after the last step

  // ---- 3D camera ----
  struct Cam3D : SimLifecycle<Camera3D> {
    Cam3D() : SimLifecycle<Camera3D>("camera3d") {}
    Impl* m;
    bool busy = false;
    bool exposed = false;     ///< the scene of the acquisition under way is frozen
    double t_trigger = 0.0;
    double t_exposure = 0.0;
    std::int64_t count_at = 0;  ///< E2 at the exposure
    render::SceneState snapshot;
    std::uint64_t n = 0;
    Status trigger() override {
      const Status s = check();
      if (s != Status::kOk) return s;
      if (busy) return Status::kBusy;
      busy = true;
      exposed = false;
      t_trigger = m->twin.timeS();
      exposeIfDue();
      return Status::kOk;
    }
    /// Freezes the scene at the first instant (physics step) camera3d_exposure_delay_s after the
    /// trigger.
    void exposeIfDue() {
      if (!busy || exposed || m->twin.timeS() < t_trigger + m->cfg.camera3d_exposure_delay_s - 1e-12) return;
      exposed = true;
      t_exposure = m->twin.timeS();
      count_at = m->e2.value();
      snapshot = m->scene();
    }
    Result<Frame3D> fetch(double timeout_s) override {
      const Status s = check();
      if (s != Status::kOk) return Result<Frame3D>::failure(s, "camera not running");
      if (!busy) return Result<Frame3D>::failure(Status::kInvalidArgument, "no acquisition triggered");
      const double ready = t_trigger + m->cfg.acquisition_s;
      if (m->twin.timeS() < ready && timeout_s > 0) {
        m->clock.waitUntil(std::min(ready, m->twin.timeS() + timeout_s));
      }
      if (m->twin.timeS() < ready - 1e-12) return Result<Frame3D>::failure(Status::kTimeout, "acquiring");
      exposeIfDue();  // a delay of the whole acquisition, fetched on the step that ends it
      busy = false;
      ++n;
      std::uniform_real_distribution<double> u(0.0, 1.0);
      if (m->cfg.camera3d_fails || u(m->fault_rng) < m->cfg.camera3d_fail_probability) {
        return Result<Frame3D>::failure(Status::kDeviceError, "no frame from the 3D camera (sensor dropout)");
      }
      const auto t0 = std::chrono::steady_clock::now();
      const render::DepthCapture c = m->renderer().render(snapshot, m->cfg.camera3d, m->seed * 7919 + n);
      m->render_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      if (!c.error.empty()) return Result<Frame3D>::failure(Status::kDeviceError, c.error);
      Frame3D f;
      f.width = c.intrinsics.width;
      f.height = c.intrinsics.height;
      f.depth = c.depth_z16;
      f.depth_scale_m = c.depth_scale_m;
      f.intrinsics = {c.intrinsics.fx_px, c.intrinsics.fy_px, c.intrinsics.cx_px, c.intrinsics.cy_px};
      f.intensity = cv::Mat(f.height, f.width, CV_8UC1, const_cast<std::uint8_t*>(c.intensity.data())).clone();
      f.timestamp_s = m->cfg.camera3d_stamps_exposure ? t_exposure : t_trigger;
      f.encoder_count = count_at;
      return Result<Frame3D>::success(std::move(f));
    }
  };
  Cam3D cam3d;

  // ---- encoders ----
  struct Enc : SimLifecycle<Encoder> {
    Enc() : SimLifecycle<Encoder>("encoder") {}
    Impl* m;
    int k = 0;
    CounterUnwrapper unwrap;
    std::int64_t value() { return unwrap.update(m->twin.encoderCount(k)); }
    Result<EncoderSample> read() override {
      const Status s = check();
      if (s != Status::kOk) return Result<EncoderSample>::failure(s, "encoder not running");
      return Result<EncoderSample>::success({value(), m->twin.timeS()});
    }
    EncoderLatch latched;  ///< the last edge of its eye (afterStep), at the physics step it came
    bool eye_seen = false;  ///< its eye at the last physics step
    /// The eye's state after a physics step: an edge latches the count of that step.
    void watchEye(bool eye) {
      if (eye != eye_seen) latched = {value(), eye, latched.sequence + 1};
      eye_seen = eye;
    }
    Result<EncoderLatch> latch() override {
      const Status s = check();
      if (s != Status::kOk) return Result<EncoderLatch>::failure(s, "encoder not running");
      if (!m->cfg.latch_eyes) return Encoder::latch();
      return Result<EncoderLatch>::success(latched);
    }
    double countsPerMm() const override { return hal::countsPerMm(m->cfg.twin.encoders[static_cast<size_t>(k)]); }
  };
  Enc e1, e2;

  // ---- manipulator ----
  struct Manip : SimLifecycle<Manipulator> {
    Manip() : SimLifecycle<Manipulator>("manipulator") {}
    Impl* m;
    Status moveTo(const Eigen::Vector3d& target, double speed) override {
      const Status s = check();
      if (s != Status::kOk) return s;
      if (m->twin.manipulatorStatus() == sim::ManipulatorStatus::kMoving) m->twin.stopMotion();
      if (m->twin.manipulatorStatus() == sim::ManipulatorStatus::kFault) m->twin.clearFault();
      sim::MoveRefusal why = sim::MoveRefusal::kNone;
      m->twin.moveTo(target, speed, &why);
      switch (why) {
        case sim::MoveRefusal::kNone: return Status::kOk;
        case sim::MoveRefusal::kBusy: return Status::kBusy;  // still braking from the last move
        case sim::MoveRefusal::kFault: return Status::kDeviceError;
        case sim::MoveRefusal::kBadRequest:
        case sim::MoveRefusal::kOutsideWorkspace: return Status::kInvalidArgument;
      }
      return Status::kDeviceError;
    }
    Status penDown() override {
      const Status s = check();
      if (s != Status::kOk) return s;
      m->twin.penDown(-1);
      return Status::kOk;
    }
    Status penUp() override {
      const Status s = check();
      if (s != Status::kOk) return s;
      m->twin.penUp();
      return Status::kOk;
    }
    Result<ManipulatorState> state() override {
      const Status s = check();
      if (s != Status::kOk) return Result<ManipulatorState>::failure(s, "manipulator not running");
      switch (m->twin.manipulatorStatus()) {
        case sim::ManipulatorStatus::kIdle: return Result<ManipulatorState>::success(ManipulatorState::kIdle);
        case sim::ManipulatorStatus::kMoving: return Result<ManipulatorState>::success(ManipulatorState::kMoving);
        default:
          return Result<ManipulatorState>{Status::kOk, m->twin.manipulatorState().fault, ManipulatorState::kFault};
      }
    }
    Status stopMotion() override {
      m->twin.stopMotion();
      return Status::kOk;
    }
    Result<ChalkReading> chalk() override {
      const Status s = check();
      if (s != Status::kOk) return Result<ChalkReading>::failure(s, "manipulator not running");
      if (!m->cfg.chalk_sensor) return Manipulator::chalk();
      if (m->cfg.chalk_sensor_fail_probability > 0.0 &&
          std::uniform_real_distribution<double>(0.0, 1.0)(m->chalk_rng) < m->cfg.chalk_sensor_fail_probability)
        return Result<ChalkReading>::failure(Status::kTimeout, "chalk holder sensor: no answer");
      const sim::ChalkContact c = m->twin.manipulatorState().chalk;
      ChalkReading r;
      r.compression_m = c.touching ? c.compression_m : 0.0;
      r.bottomed_out = c.bottomed_out;
      r.timestamp_s = m->twin.timeS();
      return Result<ChalkReading>::success(r);
    }
  };
  Manip manip;

  // ---- I/O ----
  struct Io : SimLifecycle<IoBus> {
    Io() : SimLifecycle<IoBus>("io") {}
    Impl* m;
    Result<bool> photoEye(const std::string& station) override {
      const Status s = check();
      if (s != Status::kOk) return Result<bool>::failure(s, "io not running");
      double y = 0.0;
      if (station == "detection") {
        y = m->eye_y;
      } else if (station == "camera3d") {
        y = m->cfg.camera3d.T_world_camera.translation().y();
      } else if (station == "chalk") {
        y = m->cfg.twin.line.chalk_y_m;
      } else {
        return Result<bool>::failure(Status::kInvalidArgument, "no photo-eye named " + station);
      }
      return Result<bool>::success(m->billetAt(y));
    }
    Status setAlarm(const std::string&, bool) override { return check(); }
  };
  Io io;

  /// The detection photo-eye's station: where the two MT cameras' row 0 meets the faces.
  static double detectionEyeY(const SimLineConfig& c) {
    return 0.5 * (mtCameraGeometry(c.camera_a, sim::BilletFace::kA, c.layout).row0_y_m +
                  mtCameraGeometry(c.camera_b, sim::BilletFace::kB, c.layout).row0_y_m);
  }
  static SimLineConfig placeE1(SimLineConfig c) {
    if (c.e1_at_detection_eye && !c.twin.encoders.empty()) c.twin.encoders[0].y_m = detectionEyeY(c);
    return c;
  }

  Impl(SimLineConfig c, std::uint64_t s)
      : cfg(placeE1(std::move(c))), seed(s), twin(cfg.twin, s), fault_rng(s ^ 0xFA17u), drop_rng(s ^ 0xD809u),
        chalk_rng(s ^ 0xC4A1Cu) {
    clock.m = this;
    cam_a.m = cam_b.m = this;
    cam_a.face = sim::BilletFace::kA;
    cam_b.face = sim::BilletFace::kB;
    cam_a.dev_name = "camera_a";
    cam_b.dev_name = "camera_b";
    cam3d.m = this;
    e1.m = e2.m = this;
    e1.k = 0;
    e2.k = 1;
    e1.dev_name = "e1";
    e2.dev_name = "e2";
    manip.m = this;
    io.m = this;
    geom_a = mtCameraGeometry(cfg.camera_a, sim::BilletFace::kA, cfg.layout);
    geom_b = mtCameraGeometry(cfg.camera_b, sim::BilletFace::kB, cfg.layout);
    eye_y = detectionEyeY(cfg);
  }

  /// A billet spans station y (what a photo-eye there sees).
  bool billetAt(double y) const {
    for (int b = 0; b < twin.billetCount(); ++b) {
      const double head = twin.billetPose(b).translation().y();
      const double tail = twin.billetPointWorld(b, Eigen::Vector3d(0, -twin.billetGeometry(b).length_m, 0)).y();
      if (head >= y && tail <= y) return true;
    }
    return false;
  }

  render::SceneState scene() const {
    render::SceneState s = render::emptyLineScene(cfg.layout);
    for (int b = 0; b < twin.billetCount(); ++b) {
      render::BilletInstance inst;
      inst.geometry = twin.billetGeometry(b);
      inst.T_world_billet = twin.billetPose(b);
      inst.flaws = twin.billetFlaws(b);
      for (const auto& rec : twin.chalkStrokes()) {
        if (rec.billet_id == b && !rec.stroke.points.empty()) inst.chalk.push_back(rec.stroke);
      }
      if (static_cast<size_t>(b) < extra_chalk.size()) {
        for (const auto& st : extra_chalk[static_cast<size_t>(b)]) inst.chalk.push_back(st);
      }
      inst.mt = cfg.mt_surface;
      inst.mt.seed = seed * 131 + static_cast<std::uint64_t>(b) + 1;
      inst.wet = cfg.wet;
      inst.wet.seed = seed * 137 + static_cast<std::uint64_t>(b) + 1;
      s.billets.push_back(std::move(inst));
    }
    return s;
  }

  /// Billet poses every truth_history_every_s (audit only), per billet while any of it is within
  /// kAuditMarginM of the 3D camera, the chalk or between: the audits ask between a flaw's 3D
  /// frame and its chalk. A train of billets waiting upstream or gone downstream is not kept, so
  /// the history grows with the billets, not with billets x run time (with it and the pushes'
  /// history, a train of 20 billets peaked at 1.95 GB). Each pose is kept as its 3 x 4 rows
  /// (the Isometry's fourth is 0 0 0 1): 104 bytes a sample, 2.3 MB for a 14 m billet at
  /// 0.2 m/s.
  struct PoseSample {
    double t_s = 0.0;
    Eigen::Matrix<double, 3, 4> rows;
    Eigen::Isometry3d pose() const {
      Eigen::Isometry3d p = Eigen::Isometry3d::Identity();
      p.matrix().topRows<3>() = rows;
      return p;
    }
  };
  std::vector<std::vector<PoseSample>> history;  ///< per billet
  bool history_started = false;
  double history_last_t_s = 0.0;
  void recordPoses() {
    const double t = twin.timeS();
    if (history_started && t < history_last_t_s + cfg.truth_history_every_s - 1e-12) return;
    history_started = true;
    history_last_t_s = t;
    const sim::LineConfig& line = cfg.twin.line;
    const double cam3d_y = cfg.camera3d.T_world_camera.translation().y();
    const double from_y = std::min(cam3d_y, line.chalk_y_m) - kAuditMarginM;
    const double to_y = std::max(cam3d_y, line.chalk_y_m) + kAuditMarginM;
    history.resize(static_cast<size_t>(twin.billetCount()));
    for (int b = 0; b < twin.billetCount(); ++b) {
      const Eigen::Isometry3d pose = twin.billetPose(b);
      const double head_y = pose.translation().y();  // B's origin: the head, on the ridge
      if (head_y < from_y || head_y - twin.billetGeometry(b).length_m > to_y) continue;
      history[static_cast<size_t>(b)].push_back({t, pose.matrix().topRows<3>()});
    }
  }

  /// After every physics step: the pose history and the 2D cameras' encoder trigger.
  void afterStep() {
    recordPoses();
    cam3d.exposeIfDue();
    const std::int64_t c = e1.value();
    const bool eye = billetAt(eye_y);
    // Each encoder latches the edges of its station's eye: E1 the detection eye's, E2 the 3D
    // camera's.
    e1.watchEye(eye);
    e2.watchEye(billetAt(cfg.camera3d.T_world_camera.translation().y()));
    // The detection eye just saw a head: the trigger counts from here, and takes a frame.
    const bool onto_billet = eye && !last_eye_detection;
    last_eye_detection = eye;
    if (!trigger_primed || (onto_billet && cfg.trigger_from_head)) {
      last_trigger_count = c;
      trigger_primed = true;
      if (!onto_billet || !cfg.trigger_from_head) return;
    } else {
      const double every = cfg.trigger_every_mm * e1.countsPerMm();
      if (static_cast<double>(c - last_trigger_count) < every) return;
      last_trigger_count = c;
    }
    if (twin.billetCount() == 0) return;
    const render::SceneState s = scene();
    for (Cam2D* cam : {&cam_a, &cam_b}) {
      if (!cam->open_ || !cam->started_ || cam->trigger.mode != Trigger2D::Mode::kEveryMm) continue;
      const auto t0 = std::chrono::steady_clock::now();
      const render::MtCameraConfig& mc = cam->face == sim::BilletFace::kA ? cfg.camera_a : cfg.camera_b;
      render::MtImage& img = cam->rendered;
      renderer().render(s, mc, seed * 1000003 + cam->next_id * 2 + (cam == &cam_b), img);
      render_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      if (!img.error.empty()) continue;
      Frame2D f;
      f.image = toMat(img);
      std::uniform_real_distribution<double> u(0.0, 1.0);
      if (u(drop_rng) < cfg.camera2d_drop_probability) f.image.setTo(0);
      f.timestamp_s = twin.timeS();
      f.frame_id = cam->next_id++;
      f.encoder_count = c;
      cam->queue.push_back(std::move(f));
    }
  }
};

SimLine::SimLine(SimLineConfig config, std::uint64_t seed) {
  const std::string err = config.validate();
  if (!err.empty()) throw std::invalid_argument(err);
  impl_ = std::make_unique<Impl>(std::move(config), seed);
}
SimLine::~SimLine() = default;

sim::Twin& SimLine::twin() { return impl_->twin; }
const SimLineConfig& SimLine::config() const { return impl_->cfg; }
render::SceneState SimLine::scene() const { return impl_->scene(); }
render::DepthCapture SimLine::capture3d(std::uint64_t seed) {
  return impl_->renderer().render(impl_->scene(), impl_->cfg.camera3d, seed);
}
render::MtImage SimLine::capture2d(sim::BilletFace face, std::uint64_t seed) {
  return impl_->renderer().render(impl_->scene(),
                                face == sim::BilletFace::kA ? impl_->cfg.camera_a : impl_->cfg.camera_b, seed);
}
void SimLine::addChalk(int billet, const sim::ChalkStroke& stroke) {
  if (billet < 0) return;
  if (impl_->extra_chalk.size() <= static_cast<size_t>(billet)) impl_->extra_chalk.resize(static_cast<size_t>(billet) + 1);
  impl_->extra_chalk[static_cast<size_t>(billet)].push_back(stroke);
}
Clock& SimLine::clock() { return impl_->clock; }
Camera2D& SimLine::cameraA() { return impl_->cam_a; }
Camera2D& SimLine::cameraB() { return impl_->cam_b; }
Camera3D& SimLine::camera3d() { return impl_->cam3d; }
Encoder& SimLine::e1() { return impl_->e1; }
Encoder& SimLine::e2() { return impl_->e2; }
Manipulator& SimLine::manipulator() { return impl_->manip; }
IoBus& SimLine::io() { return impl_->io; }
void SimLine::forgetPoses(int billet) {
  if (billet >= 0 && static_cast<size_t>(billet) < impl_->history.size())
    std::vector<Impl::PoseSample>().swap(impl_->history[static_cast<size_t>(billet)]);
}

std::optional<Eigen::Isometry3d> SimLine::billetPoseAt(int billet, double t_s) const {
  if (billet < 0 || static_cast<size_t>(billet) >= impl_->history.size() || !std::isfinite(t_s)) return std::nullopt;
  const auto& h = impl_->history[static_cast<size_t>(billet)];
  if (h.empty()) return std::nullopt;
  // The first sample at or after t_s.
  const auto it = std::lower_bound(h.begin(), h.end(), t_s, [](const auto& s, double t) { return s.t_s < t; });
  if (it == h.end()) {
    if (std::abs(h.back().t_s - t_s) < 1e-9) return h.back().pose();
    return std::nullopt;
  }
  const size_t i1 = static_cast<size_t>(it - h.begin());
  if (i1 == 0 || std::abs(h[i1].t_s - t_s) < 1e-12) {
    if (std::abs(h[i1].t_s - t_s) > impl_->cfg.truth_history_every_s) return std::nullopt;
    return h[i1].pose();
  }
  const size_t i0 = i1 - 1;
  const Eigen::Isometry3d a = h[i0].pose();
  const Eigen::Isometry3d b = h[i1].pose();
  const double w = (t_s - h[i0].t_s) / (h[i1].t_s - h[i0].t_s);
  Eigen::Isometry3d p = Eigen::Isometry3d::Identity();
  p.linear() = Eigen::Quaterniond(a.linear()).slerp(w, Eigen::Quaterniond(b.linear())).toRotationMatrix();
  p.translation() = (1 - w) * a.translation() + w * b.translation();
  return p;
}
double SimLine::renderSeconds() const { return impl_->render_s; }

}  // namespace billetmark::hal

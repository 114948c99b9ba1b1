// The `aravis` backend: the 2D MT cameras and the 3D camera over GigE Vision / USB3 Vision (Aravis). Settings:
// hal/plant_backends.hpp. A frame is copied out of Aravis' buffer and the buffer goes back to
// the stream at once, so a slow consumer loses frames to the stream's own accounting, never to
// a buffer it holds.
#include <arv.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "hal/plant_backends.hpp"
#include "settings.hpp"

namespace billetmark::hal {
namespace {

struct GErrorText {
  GError* e = nullptr;
  ~GErrorText() { g_clear_error(&e); }
  /// The error's message and clears it; "" when there was none.
  std::string take() {
    std::string s = e && e->message ? e->message : "";
    g_clear_error(&e);
    return s;
  }
  bool set() const { return e != nullptr; }
};

struct AravisConfig {
  std::string id;
  ArvPixelFormat format = ARV_PIXEL_FORMAT_MONO_8;
  std::string format_name = "Mono8";
  std::string trigger_source = "Line1";
  double every_mm = 0.0;  ///< 0: not given
  double exposure_us = -1.0, gain = -1.0;
  int buffers = 8;
  std::string encoder_chunk;
};

/// The cameras Aravis finds, for an error message.
std::string camerasFound() {
  arv_update_device_list();
  const unsigned n = arv_get_n_devices();
  std::string s;
  for (unsigned i = 0; i < n; ++i) s += (s.empty() ? "" : ", ") + std::string(arv_get_device_id(i));
  return s.empty() ? "none" : s;
}

/// What both kinds of camera hold: the ArvCamera, its stream with its buffers, whether it is
/// acquiring, and the last error (all under the device's mutex, which callers take).
class AravisLink {
 protected:
  AravisLink(std::string name, std::string id, int buffers) : name_(std::move(name)), id_(std::move(id)), buffers_(buffers) {}
  ~AravisLink() { release(); }

  /// The camera by its id; false with the cameras there are in the message when it is not there.
  bool connect() {
    GErrorText err;
    camera_ = arv_camera_new(id_.c_str(), &err.e);
    if (camera_) return true;
    last_error_ = name_ + ": no camera '" + id_ + "' (" + err.take() + "; cameras found: " + camerasFound() + ")";
    return false;
  }
  /// `call` (which reports into err), and whether Aravis reported nothing; its message kept.
  template <class F>
  bool step(const std::string& what, F&& call) {
    GErrorText err;
    call(err);
    return failIf(err, what) == Status::kOk;
  }
  /// The pixel format, and the exposure time when one is given (>= 0).
  bool setFormatAndExposure(ArvPixelFormat format, const std::string& format_name, double exposure_us) {
    bool ok = step("pixel format " + format_name, [&](GErrorText& e) { arv_camera_set_pixel_format(camera_, format, &e.e); });
    if (ok && exposure_us >= 0.0)
      ok = step("exposure time", [&](GErrorText& e) { arv_camera_set_exposure_time(camera_, exposure_us, &e.e); });
    return ok;
  }
  /// The stream and its buffers of the camera's payload size.
  bool openStream() {
    GErrorText err;
    stream_ = arv_camera_create_stream(camera_, nullptr, nullptr, &err.e);
    if (failIf(err, "stream") != Status::kOk) return false;
    if (!stream_) {
      last_error_ = name_ + ": cannot open its stream";
      return false;
    }
    const std::size_t payload = arv_camera_get_payload(camera_, &err.e);
    if (failIf(err, "payload size") != Status::kOk) return false;
    if (payload == 0) {
      last_error_ = name_ + ": the camera reports a payload of 0 bytes";
      return false;
    }
    for (int i = 0; i < buffers_; ++i) arv_stream_push_buffer(stream_, arv_buffer_new(payload, nullptr));
    return true;
  }
  Status startAcquisition() {
    if (!camera_) return Status::kNotOpen;
    GErrorText err;
    arv_camera_start_acquisition(camera_, &err.e);
    started_ = !err.set();
    return failIf(err, "start");
  }
  Status stopAcquisition() {
    if (!camera_) return Status::kNotOpen;
    GErrorText err;
    arv_camera_stop_acquisition(camera_, &err.e);
    started_ = false;
    return failIf(err, "stop");
  }
  /// The next buffer of the stream within timeout_s (0: only one already there), or null.
  ArvBuffer* pop(double timeout_s) {
    const auto us = static_cast<guint64>(std::max(timeout_s, 0.0) * 1e6);
    return us > 0 ? arv_stream_timeout_pop_buffer(stream_, us) : arv_stream_try_pop_buffer(stream_);
  }
  /// Why a popped buffer holds no frame ("" when it holds one).
  std::string transferProblem(ArvBuffer* b) const {
    const ArvBufferStatus st = arv_buffer_get_status(b);
    return st == ARV_BUFFER_STATUS_SUCCESS ? ""
                                           : name_ + ": frame lost in transfer (Aravis buffer status " + std::to_string(st) + ")";
  }
  std::string lastErrorText() const {
    std::lock_guard<std::mutex> lock(mu_);
    return last_error_;
  }
  /// kOk when Aravis reported nothing; else kDeviceError, its message kept for lastError().
  Status failIf(GErrorText& err, const std::string& what) {
    if (!err.set()) return Status::kOk;
    last_error_ = name_ + ": " + what + ": " + err.take();
    return Status::kDeviceError;
  }
  void release() {
    if (camera_ && started_) arv_camera_stop_acquisition(camera_, nullptr);
    started_ = false;
    if (stream_) g_object_unref(stream_);
    if (camera_) g_object_unref(camera_);
    stream_ = nullptr;
    camera_ = nullptr;
  }

  std::string name_, id_;
  int buffers_ = 4;
  mutable std::mutex mu_;
  ArvCamera* camera_ = nullptr;
  ArvStream* stream_ = nullptr;
  bool started_ = false;
  std::string last_error_;
};

class AravisCamera final : public Camera2D, AravisLink {
 public:
  AravisCamera(std::string name, AravisConfig cfg, Clock* clock)
      : AravisLink(std::move(name), cfg.id, cfg.buffers), cfg_(std::move(cfg)), clock_(clock) {}
  ~AravisCamera() override { close(); }
  const std::string& name() const override { return name_; }

  Status open() override {
    std::lock_guard<std::mutex> lock(mu_);
    if (camera_) return Status::kOk;
    if (!connect()) return Status::kDeviceError;
    bool ok = setFormatAndExposure(cfg_.format, cfg_.format_name, cfg_.exposure_us);
    if (ok && cfg_.gain >= 0.0) ok = step("gain", [&](GErrorText& e) { arv_camera_set_gain(camera_, cfg_.gain, &e.e); });
    if (ok && !cfg_.encoder_chunk.empty()) {
      const std::string list = cfg_.encoder_chunk;
      ok = step("chunk " + list, [&](GErrorText& e) { arv_camera_set_chunks(camera_, list.c_str(), &e.e); });
      if (ok) {
        chunks_ = arv_camera_create_chunk_parser(camera_);
        ok = chunks_ != nullptr;
        if (!ok) last_error_ = name_ + ": the camera has no chunk data for " + list;
      }
    }
    if (ok) ok = openStream();
    if (!ok) {
      releaseAll();
      return Status::kDeviceError;
    }
    return Status::kOk;
  }

  Status close() override {
    std::lock_guard<std::mutex> lock(mu_);
    releaseAll();
    return Status::kOk;
  }

  Status start() override {
    std::lock_guard<std::mutex> lock(mu_);
    return startAcquisition();
  }

  Status stop() override {
    std::lock_guard<std::mutex> lock(mu_);
    return stopAcquisition();
  }

  Status setTrigger(const Trigger2D& t) override {
    std::lock_guard<std::mutex> lock(mu_);
    if (!camera_) return Status::kNotOpen;
    if (t.mode == Trigger2D::Mode::kEveryMm && cfg_.every_mm > 0.0 && std::abs(t.every_mm - cfg_.every_mm) > 1e-9) {
      last_error_ = name_ + ": its trigger is wired for every " + std::to_string(cfg_.every_mm) + " mm, not " +
                    std::to_string(t.every_mm);
      return Status::kInvalidArgument;
    }
    const std::string source = t.mode == Trigger2D::Mode::kSoftware ? "Software" : cfg_.trigger_source;
    GErrorText err;
    arv_camera_set_trigger(camera_, source.c_str(), &err.e);
    return failIf(err, "trigger source " + source);
  }

  Status softwareTrigger() override {
    std::lock_guard<std::mutex> lock(mu_);
    if (!camera_) return Status::kNotOpen;
    if (!started_) return Status::kNotStarted;
    GErrorText err;
    arv_camera_software_trigger(camera_, &err.e);
    return failIf(err, "software trigger");
  }

  Result<Frame2D> grab(double timeout_s) override {
    std::lock_guard<std::mutex> lock(mu_);
    if (!camera_) return Result<Frame2D>::failure(Status::kNotOpen, name_ + ": open() first");
    if (!started_) return Result<Frame2D>::failure(Status::kNotStarted, name_ + ": start() first");
    ArvBuffer* b = pop(timeout_s);
    if (!b) return Result<Frame2D>::failure(Status::kTimeout, name_ + ": no frame within the timeout");
    Result<Frame2D> r = toFrame(b);
    arv_stream_push_buffer(stream_, b);
    return r;
  }

  std::string lastError() const override { return lastErrorText(); }

 private:
  Result<Frame2D> toFrame(ArvBuffer* b) {
    if (const std::string lost = transferProblem(b); !lost.empty()) return Result<Frame2D>::failure(Status::kDeviceError, lost);
    const int w = arv_buffer_get_image_width(b), h = arv_buffer_get_image_height(b);
    const ArvPixelFormat pf = arv_buffer_get_image_pixel_format(b);
    std::size_t size = 0;
    const auto* data = static_cast<const std::uint8_t*>(arv_buffer_get_image_data(b, &size));
    int type = -1;
    std::size_t bytes_px = 0;
    if (pf == ARV_PIXEL_FORMAT_MONO_8) {
      type = CV_8UC1;
      bytes_px = 1;
    } else if (pf == ARV_PIXEL_FORMAT_MONO_12 || pf == ARV_PIXEL_FORMAT_MONO_16) {
      type = CV_16UC1;
      bytes_px = 2;
    }
    if (type < 0)
      return Result<Frame2D>::failure(Status::kDeviceError,
                                      name_ + ": the camera sent pixel format 0x" + hex(pf) + ", not Mono8/12/16");
    if (w <= 0 || h <= 0 || !data || size < static_cast<std::size_t>(w) * h * bytes_px)
      return Result<Frame2D>::failure(Status::kDeviceError, name_ + ": a frame shorter than its size says");
    Frame2D f;
    f.image = cv::Mat(h, w, type);
    std::memcpy(f.image.data, data, static_cast<std::size_t>(w) * h * bytes_px);
    f.frame_id = arv_buffer_get_frame_id(b);
    f.timestamp_s = clock_ ? clock_->nowS() : 0.0;
    if (chunks_) {
      GErrorText err;
      const gint64 v = arv_chunk_parser_get_integer_value(chunks_, b, ("Chunk" + cfg_.encoder_chunk).c_str(), &err.e);
      if (err.set())
        return Result<Frame2D>::failure(Status::kDeviceError, name_ + ": no encoder chunk in the frame: " + err.take());
      f.encoder_count = unwrap_.update(static_cast<std::uint32_t>(v));
    }
    return Result<Frame2D>::success(std::move(f));
  }

  static std::string hex(unsigned v) {
    char s[16];
    std::snprintf(s, sizeof s, "%08x", v);
    return s;
  }

  void releaseAll() {
    release();
    if (chunks_) g_object_unref(chunks_);
    chunks_ = nullptr;
  }

  AravisConfig cfg_;
  Clock* clock_ = nullptr;
  ArvChunkParser* chunks_ = nullptr;
  CounterUnwrapper unwrap_;
};

struct AravisDepthConfig {
  std::string id;
  ArvPixelFormat format = ARV_PIXEL_FORMAT_COORD3D_C_16;
  std::string format_name = "Coord3D_C16";
  std::optional<double> depth_scale_mm;      ///< unset: the camera's Scan3dCoordinateScale
  std::optional<double> fx, fy, cx, cy;      ///< unset: the camera's Scan3d focal length, principal point
  int invalid_value = 0;                     ///< the depth value of a pixel without a return
  bool intensity = false;                    ///< a Mono8 part of a multipart frame is the intensity
  double exposure_us = -1.0;
  int buffers = 4;
  double exposure_delay_s = 0.0;             ///< from the trigger to the instant the frame shows
};

/// The 3D camera (structured light) over GigE Vision / USB3 Vision: software-triggered, its
/// range as Coord3D_C16 (or Mono16) and, from a multipart frame, its Mono8 intensity.
class AravisDepthCamera final : public Camera3D, AravisLink {
 public:
  AravisDepthCamera(std::string name, AravisDepthConfig cfg, Clock* clock)
      : AravisLink(std::move(name), cfg.id, cfg.buffers), cfg_(std::move(cfg)), clock_(clock) {}
  ~AravisDepthCamera() override { close(); }
  const std::string& name() const override { return name_; }

  Status open() override {
    std::lock_guard<std::mutex> lock(mu_);
    if (camera_) return Status::kOk;
    if (!connect()) return Status::kDeviceError;
    bool ok = setFormatAndExposure(cfg_.format, cfg_.format_name, cfg_.exposure_us);
    if (ok && cfg_.intensity)
      ok = step("multipart frames (for the intensity)", [&](GErrorText& e) { arv_camera_gv_set_multipart(camera_, TRUE, &e.e); });
    // What the settings leave open is read from the camera's Scan3d features (GenICam SFNC).
    using_ = cfg_;
    auto fromCamera = [&](std::optional<double>& v, const char* feature, const char* key) {
      if (!ok || v) return;
      GErrorText e;
      const double x = arv_camera_get_float(camera_, feature, &e.e);
      if (e.set() || !std::isfinite(x)) {
        last_error_ = name_ + ": set " + key + ": the camera has no " + feature + (e.set() ? " (" + e.take() + ")" : "");
        ok = false;
        return;
      }
      v = x;
    };
    fromCamera(using_.depth_scale_mm, "Scan3dCoordinateScale", "depth_scale_mm");
    fromCamera(using_.fx, "Scan3dFocalLength", "fx_px");
    if (ok && !using_.fy) using_.fy = using_.fx;
    fromCamera(using_.cx, "Scan3dPrincipalPointU", "cx_px");
    fromCamera(using_.cy, "Scan3dPrincipalPointV", "cy_px");
    if (ok && !(*using_.depth_scale_mm > 0.0 && *using_.fx > 0.0 && *using_.fy > 0.0)) {
      last_error_ = name_ + ": the depth scale and focal lengths must be > 0";
      ok = false;
    }
    if (ok) ok = step("software trigger", [&](GErrorText& e) { arv_camera_set_trigger(camera_, "Software", &e.e); });
    if (ok) ok = openStream();
    if (!ok) {
      release();
      return Status::kDeviceError;
    }
    return Status::kOk;
  }

  Status close() override {
    std::lock_guard<std::mutex> lock(mu_);
    release();
    triggered_ = false;
    return Status::kOk;
  }

  Status start() override {
    std::lock_guard<std::mutex> lock(mu_);
    return startAcquisition();
  }

  Status stop() override {
    std::lock_guard<std::mutex> lock(mu_);
    triggered_ = false;
    return stopAcquisition();
  }

  Status trigger() override {
    std::lock_guard<std::mutex> lock(mu_);
    if (!camera_) return Status::kNotOpen;
    if (!started_) return Status::kNotStarted;
    if (triggered_) return Status::kBusy;
    // A frame left over from an acquisition nobody fetched is not this trigger's.
    while (ArvBuffer* old = arv_stream_try_pop_buffer(stream_)) arv_stream_push_buffer(stream_, old);
    GErrorText err;
    arv_camera_software_trigger(camera_, &err.e);
    const Status s = failIf(err, "software trigger");
    if (s == Status::kOk) {
      triggered_ = true;
      t_trigger_ = clock_ ? clock_->nowS() : 0.0;
    }
    return s;
  }

  Result<Frame3D> fetch(double timeout_s) override {
    std::lock_guard<std::mutex> lock(mu_);
    if (!camera_) return Result<Frame3D>::failure(Status::kNotOpen, name_ + ": open() first");
    if (!started_) return Result<Frame3D>::failure(Status::kNotStarted, name_ + ": start() first");
    if (!triggered_) return Result<Frame3D>::failure(Status::kInvalidArgument, name_ + ": no acquisition triggered");
    ArvBuffer* b = pop(timeout_s);
    if (!b) return Result<Frame3D>::failure(Status::kTimeout, name_ + ": acquiring");
    triggered_ = false;
    Result<Frame3D> r = toFrame(b);
    arv_stream_push_buffer(stream_, b);
    return r;
  }

  std::string lastError() const override { return lastErrorText(); }

 private:
  Result<Frame3D> toFrame(ArvBuffer* b) {
    if (const std::string lost = transferProblem(b); !lost.empty()) return Result<Frame3D>::failure(Status::kDeviceError, lost);
    // The range is the part in the depth format; the intensity a Mono8 part of the same size.
    const guint parts = std::max(1u, arv_buffer_get_n_parts(b));
    int depth_part = -1, intensity_part = -1;
    for (guint i = 0; i < parts; ++i) {
      const ArvPixelFormat pf = arv_buffer_get_part_pixel_format(b, i);
      if (depth_part < 0 && pf == using_.format) depth_part = static_cast<int>(i);
      else if (intensity_part < 0 && pf == ARV_PIXEL_FORMAT_MONO_8) intensity_part = static_cast<int>(i);
    }
    if (depth_part < 0)
      return Result<Frame3D>::failure(Status::kDeviceError, name_ + ": the frame has no " + using_.format_name + " part");
    const int w = arv_buffer_get_part_width(b, depth_part), h = arv_buffer_get_part_height(b, depth_part);
    std::size_t size = 0;
    const void* data = arv_buffer_get_part_data(b, depth_part, &size);
    const std::size_t n = static_cast<std::size_t>(std::max(w, 0)) * static_cast<std::size_t>(std::max(h, 0));
    if (w <= 0 || h <= 0 || !data || size < n * 2)
      return Result<Frame3D>::failure(Status::kDeviceError, name_ + ": a frame shorter than its size says");
    Frame3D f;
    f.width = w;
    f.height = h;
    f.depth.resize(n);
    std::memcpy(f.depth.data(), data, n * 2);
    if (using_.invalid_value != 0)
      for (auto& d : f.depth) d = d == using_.invalid_value ? 0 : d;
    f.depth_scale_m = *using_.depth_scale_mm * 1e-3;
    f.intrinsics = {*using_.fx, *using_.fy, *using_.cx, *using_.cy};
    if (using_.intensity) {
      if (intensity_part < 0 || arv_buffer_get_part_width(b, intensity_part) != w ||
          arv_buffer_get_part_height(b, intensity_part) != h)
        return Result<Frame3D>::failure(Status::kDeviceError,
                                        name_ + ": the frame has no Mono8 intensity part of its range's size");
      std::size_t isize = 0;
      const void* idata = arv_buffer_get_part_data(b, intensity_part, &isize);
      if (!idata || isize < n) return Result<Frame3D>::failure(Status::kDeviceError, name_ + ": a short intensity part");
      f.intensity = cv::Mat(h, w, CV_8UC1);
      std::memcpy(f.intensity.data, idata, n);
    }
    f.timestamp_s = t_trigger_ + using_.exposure_delay_s;
    return Result<Frame3D>::success(std::move(f));
  }

  AravisDepthConfig cfg_;    ///< as the site gives it
  AravisDepthConfig using_;  ///< completed from the camera at open
  Clock* clock_ = nullptr;
  bool triggered_ = false;
  double t_trigger_ = 0.0;
};

DeviceHandle makeAravisDepth(const BackendContext& ctx, std::string& error) {
  detail::Settings s(ctx.choice.settings);
  AravisDepthConfig c;
  c.id = s.requiredText("id");
  c.format_name = s.choice("depth_format", {"Coord3D_C16", "Mono16"});
  c.format = c.format_name == "Mono16" ? ARV_PIXEL_FORMAT_MONO_16 : ARV_PIXEL_FORMAT_COORD3D_C_16;
  c.depth_scale_mm = s.number("depth_scale_mm", 1e-6, 1e3);
  c.fx = s.number("fx_px", 1.0, 1e6);
  c.fy = s.number("fy_px", 1.0, 1e6);
  c.cx = s.number("cx_px", -1e5, 1e5);
  c.cy = s.number("cy_px", -1e5, 1e5);
  c.invalid_value = s.integer("invalid_value", 0, 65535, 0);
  c.intensity = s.choice("intensity", {"none", "multipart"}) == "multipart";
  c.exposure_us = s.number("exposure_us", 1.0, 1e8, -1.0);
  c.buffers = s.integer("buffers", 2, 64, 4);
  c.exposure_delay_s = s.number("exposure_delay_ms", 0.0, 10000.0, 0.0) * 1e-3;
  s.refuseUnknown("aravis");
  if (!s.ok()) {
    error = s.error();
    return {};
  }
  if (!ctx.clock) {
    error = "no clock to time its frames";
    return {};
  }
  return {nullptr,
          std::make_unique<AravisDepthCamera>(std::string(toString(ctx.role)) + " (aravis " + c.id + ")", c, ctx.clock)};
}

DeviceHandle makeAravis(const BackendContext& ctx, std::string& error) {
  if (ctx.role == Role::kCamera3D) return makeAravisDepth(ctx, error);
  detail::Settings s(ctx.choice.settings);
  AravisConfig c;
  c.id = s.requiredText("id");
  c.format_name = s.choice("pixel_format", {"Mono8", "Mono12", "Mono16"});
  c.format = c.format_name == "Mono16"   ? ARV_PIXEL_FORMAT_MONO_16
             : c.format_name == "Mono12" ? ARV_PIXEL_FORMAT_MONO_12
                                         : ARV_PIXEL_FORMAT_MONO_8;
  c.trigger_source = s.text("trigger_source", "Line1");
  c.every_mm = s.number("every_mm", 1e-3, 1e6, 0.0);
  c.exposure_us = s.number("exposure_us", 1.0, 1e8, -1.0);
  c.gain = s.number("gain", 0.0, 1e6, -1.0);
  c.buffers = s.integer("buffers", 2, 256, 8);
  c.encoder_chunk = s.text("encoder_chunk", "");
  s.refuseUnknown("aravis");
  if (!s.ok()) {
    error = s.error();
    return {};
  }
  if (!ctx.clock) {
    error = "no clock to time its frames";
    return {};
  }
  return {nullptr, std::make_unique<AravisCamera>(std::string(toString(ctx.role)) + " (aravis " + c.id + ")", c, ctx.clock)};
}

}  // namespace

void registerAravisBackend(Registry& registry) { registry.add("aravis", {Role::kCameraA, Role::kCameraB, Role::kCamera3D}, makeAravis); }

/// Names Aravis' fake camera (Fake_1) findable, for tests and demonstrations without a camera.
void enableAravisFakeCamera() { arv_enable_interface("Fake"); }

}  // namespace billetmark::hal

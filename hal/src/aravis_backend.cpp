// The `aravis` backend: the 2D MT cameras over GigE Vision / USB3 Vision (Aravis). Settings:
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

class AravisCamera final : public Camera2D {
 public:
  AravisCamera(std::string name, AravisConfig cfg, Clock* clock)
      : name_(std::move(name)), cfg_(std::move(cfg)), clock_(clock) {}
  ~AravisCamera() override { release(); }
  const std::string& name() const override { return name_; }

  Status open() override {
    std::lock_guard<std::mutex> lock(mu_);
    if (camera_) return Status::kOk;
    GErrorText err;
    camera_ = arv_camera_new(cfg_.id.c_str(), &err.e);
    if (!camera_) {
      last_error_ = name_ + ": no camera '" + cfg_.id + "' (" + err.take() + "; cameras found: " + camerasFound() + ")";
      return Status::kDeviceError;
    }
    auto check = [&](const std::string& what) { return failIf(err, what) == Status::kOk; };
    arv_camera_set_pixel_format(camera_, cfg_.format, &err.e);
    bool ok = check("pixel format " + cfg_.format_name);
    if (ok && cfg_.exposure_us >= 0.0) {
      arv_camera_set_exposure_time(camera_, cfg_.exposure_us, &err.e);
      ok = check("exposure time");
    }
    if (ok && cfg_.gain >= 0.0) {
      arv_camera_set_gain(camera_, cfg_.gain, &err.e);
      ok = check("gain");
    }
    if (ok && !cfg_.encoder_chunk.empty()) {
      const std::string list = cfg_.encoder_chunk;
      arv_camera_set_chunks(camera_, list.c_str(), &err.e);
      ok = check("chunk " + list);
      if (ok) {
        chunks_ = arv_camera_create_chunk_parser(camera_);
        ok = chunks_ != nullptr;
        if (!ok) last_error_ = name_ + ": the camera has no chunk data for " + list;
      }
    }
    if (ok) {
      stream_ = arv_camera_create_stream(camera_, nullptr, nullptr, &err.e);
      ok = check("stream");
      if (ok && !stream_) {
        ok = false;
        last_error_ = name_ + ": cannot open its stream";
      }
    }
    if (ok) {
      const std::size_t payload = arv_camera_get_payload(camera_, &err.e);
      ok = check("payload size");
      if (ok && payload == 0) {
        ok = false;
        last_error_ = name_ + ": the camera reports a payload of 0 bytes";
      }
      for (int i = 0; ok && i < cfg_.buffers; ++i) arv_stream_push_buffer(stream_, arv_buffer_new(payload, nullptr));
    }
    if (!ok) {
      release();
      return Status::kDeviceError;
    }
    return Status::kOk;
  }

  Status close() override {
    std::lock_guard<std::mutex> lock(mu_);
    release();
    return Status::kOk;
  }

  Status start() override {
    std::lock_guard<std::mutex> lock(mu_);
    if (!camera_) return Status::kNotOpen;
    GErrorText err;
    arv_camera_start_acquisition(camera_, &err.e);
    started_ = !err.set();
    return failIf(err, "start");
  }

  Status stop() override {
    std::lock_guard<std::mutex> lock(mu_);
    if (!camera_) return Status::kNotOpen;
    GErrorText err;
    arv_camera_stop_acquisition(camera_, &err.e);
    started_ = false;
    return failIf(err, "stop");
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
    const auto us = static_cast<guint64>(std::max(timeout_s, 0.0) * 1e6);
    ArvBuffer* b = us > 0 ? arv_stream_timeout_pop_buffer(stream_, us) : arv_stream_try_pop_buffer(stream_);
    if (!b) return Result<Frame2D>::failure(Status::kTimeout, name_ + ": no frame within the timeout");
    Result<Frame2D> r = toFrame(b);
    arv_stream_push_buffer(stream_, b);
    return r;
  }

  std::string lastError() const override {
    std::lock_guard<std::mutex> lock(mu_);
    return last_error_;
  }

 private:
  /// kOk when Aravis reported nothing; else kDeviceError, its message kept for lastError().
  Status failIf(GErrorText& err, const std::string& what) {
    if (!err.set()) return Status::kOk;
    last_error_ = name_ + ": " + what + ": " + err.take();
    return Status::kDeviceError;
  }

  Result<Frame2D> toFrame(ArvBuffer* b) {
    const ArvBufferStatus st = arv_buffer_get_status(b);
    if (st != ARV_BUFFER_STATUS_SUCCESS)
      return Result<Frame2D>::failure(Status::kDeviceError,
                                      name_ + ": frame lost in transfer (Aravis buffer status " + std::to_string(st) + ")");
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

  void release() {
    if (camera_ && started_) arv_camera_stop_acquisition(camera_, nullptr);
    started_ = false;
    if (stream_) g_object_unref(stream_);
    if (chunks_) g_object_unref(chunks_);
    if (camera_) g_object_unref(camera_);
    stream_ = nullptr;
    chunks_ = nullptr;
    camera_ = nullptr;
  }

  std::string name_;
  AravisConfig cfg_;
  Clock* clock_ = nullptr;
  mutable std::mutex mu_;
  ArvCamera* camera_ = nullptr;
  ArvStream* stream_ = nullptr;
  ArvChunkParser* chunks_ = nullptr;
  bool started_ = false;
  CounterUnwrapper unwrap_;
  std::string last_error_;
};

DeviceHandle makeAravis(const BackendContext& ctx, std::string& error) {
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

void registerAravisBackend(Registry& registry) { registry.add("aravis", {Role::kCameraA, Role::kCameraB}, makeAravis); }

/// Names Aravis' fake camera (Fake_1) findable, for tests and demonstrations without a camera.
void enableAravisFakeCamera() { arv_enable_interface("Fake"); }

}  // namespace billetmark::hal

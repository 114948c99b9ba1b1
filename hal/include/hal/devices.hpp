#pragma once
// The hardware abstraction layer: the devices of the line as the controller sees them, shaped
// for real devices from the first line (shared/DESIGN.md, "HAL contract").
//
// - Devices are non-copyable; each has open/close and start/stop; every call returns a Status or
//   a Result and never throws across the interface or blocks longer than its timeout.
// - Every sample carries a timestamp from the line's Clock and, where the device can latch it,
//   the encoder count at exposure.
// - Backends implement these: `sim` (the twin), and later `aravis` (GigE Vision), `modbus`
//   (Modbus TCP) and `replay` (recorded sessions). The controller cannot tell them apart.

#include <opencv2/core.hpp>

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace billetmark::hal {

enum class Status {
  kOk,
  kTimeout,          ///< nothing within the timeout
  kNotOpen,          ///< open() first
  kNotStarted,       ///< start() first
  kBusy,             ///< a previous request is still running
  kInvalidArgument,  ///< the request itself is wrong (out of reach, bad parameter)
  kDeviceError,      ///< the device reported a fault (message says which)
  kUnsupported,      ///< the device has no such function (a sensor it was not fitted with)
};
const char* toString(Status s);

/// A value or the reason there is none.
template <typename T>
struct Result {
  Status status = Status::kTimeout;
  std::string message;
  std::optional<T> value;

  bool ok() const { return status == Status::kOk && value.has_value(); }
  static Result success(T v) { return Result{Status::kOk, {}, std::move(v)}; }
  static Result failure(Status s, std::string why) { return Result{s, std::move(why), std::nullopt}; }
};

/// Time, in seconds, from the line's clock: virtual time in the twin, steady time on the plant.
class Clock {
 public:
  virtual ~Clock() = default;
  virtual double nowS() const = 0;
  /// Waits until nowS() >= t_s (the twin advances its physics to get there).
  virtual void waitUntil(double t_s) = 0;
};

/// Wall time since construction, for the plant (waits sleep).
class SteadyClock : public Clock {
 public:
  SteadyClock();
  double nowS() const override;
  void waitUntil(double t_s) override;

 private:
  std::int64_t t0_ns_;
};

/// Common life cycle of every device.
class Device {
 public:
  virtual ~Device() = default;
  Device() = default;
  Device(const Device&) = delete;
  Device& operator=(const Device&) = delete;

  virtual const std::string& name() const = 0;
  virtual Status open() = 0;
  virtual Status close() = 0;
  virtual Status start() = 0;
  virtual Status stop() = 0;
  /// Why the last call that returned a failure Status failed, where the device says ("" if not).
  virtual std::string lastError() const { return {}; }
};

/// One 2D MT frame.
struct Frame2D {
  cv::Mat image;                  ///< Mono8 or Mono16
  double timestamp_s = 0.0;       ///< exposure, line clock
  std::uint64_t frame_id = 0;
  std::optional<std::int64_t> encoder_count;  ///< latched at exposure (unwrapped)
};

/// Triggering of a 2D camera.
struct Trigger2D {
  enum class Mode { kSoftware, kEveryMm } mode = Mode::kEveryMm;
  double every_mm = 100.0;        ///< travel between frames in kEveryMm
};

class Camera2D : public Device {
 public:
  virtual Status setTrigger(const Trigger2D& trigger) = 0;
  virtual Status softwareTrigger() = 0;
  /// The next frame, waiting up to timeout_s of the clock (0: poll).
  virtual Result<Frame2D> grab(double timeout_s) = 0;
};

/// Pinhole intrinsics of the 3D camera (pixels).
struct DepthIntrinsics {
  double fx_px = 0, fy_px = 0, cx_px = 0, cy_px = 0;
};

/// One 3D frame: organized depth as Z16 with its scale, and the aligned intensity image.
struct Frame3D {
  int width = 0, height = 0;
  std::vector<std::uint16_t> depth;  ///< row-major; 0 = no return
  double depth_scale_m = 0.0;        ///< metres per depth unit
  DepthIntrinsics intrinsics;
  cv::Mat intensity;                 ///< Mono8, aligned with depth
  double timestamp_s = 0.0;          ///< exposure (the instant the frame shows; at or after its
                                     ///< trigger), line clock
  std::optional<std::int64_t> encoder_count;  ///< latched at exposure (unwrapped)
};

class Camera3D : public Device {
 public:
  /// Starts an acquisition now (structured light takes a while: fetch when it is done).
  virtual Status trigger() = 0;
  /// The frame of the last trigger, waiting up to timeout_s of the clock.
  virtual Result<Frame3D> fetch(double timeout_s) = 0;
};

struct EncoderSample {
  std::int64_t count = 0;   ///< unwrapped (the device's 32-bit counter extended)
  double timestamp_s = 0.0;
};

/// The count an encoder module latched at an edge of the photo-eye wired to its latch input:
/// the count at the edge itself, not at the controller's next reading of the eye.
struct EncoderLatch {
  std::int64_t count = 0;      ///< unwrapped, at the edge
  bool rising = true;          ///< the eye saw a billet come (false: it saw one leave)
  /// Changes when a new edge has been latched (edges between two reads may count as one); 0
  /// while none is.
  std::uint64_t sequence = 0;
};

class Encoder : public Device {
 public:
  virtual Result<EncoderSample> read() = 0;
  virtual double countsPerMm() const = 0;
  /// The last edge latched. An encoder without a latch input answers kUnsupported (the
  /// default): the controller then takes the count it reads when it sees the eye's edge, up to
  /// a tick of travel after it.
  virtual Result<EncoderLatch> latch() {
    return Result<EncoderLatch>::failure(Status::kUnsupported, "the encoder latches no photo-eye edge");
  }
};

enum class ManipulatorState { kIdle, kMoving, kFault };
const char* toString(ManipulatorState s);

/// The chalk holder's travel sensor: how far the compliant holder is pushed in along the tool
/// axis. The chalk is on the surface while it is pushed in; 0 when it touches nothing.
struct ChalkReading {
  double compression_m = 0.0;
  bool bottomed_out = false;  ///< pushed in to the end of the holder's travel
  double timestamp_s = 0.0;
};

class Manipulator : public Device {
 public:
  /// Straight move of the chalk tip to `target_m` (manipulator frame M, metres) at up to
  /// speed_m_s. Returns at once; status() says when it is done.
  virtual Status moveTo(const Eigen::Vector3d& target_m, double speed_m_s) = 0;
  virtual Status penDown() = 0;
  virtual Status penUp() = 0;
  /// Idle, moving or in fault; in fault, the message says why.
  virtual Result<ManipulatorState> state() = 0;
  virtual Status stopMotion() = 0;
  /// The chalk holder now. A cell without a travel sensor answers kUnsupported (the default):
  /// the controller then cannot tell a stroke that touched from one that did not.
  virtual Result<ChalkReading> chalk() {
    return Result<ChalkReading>::failure(Status::kUnsupported, "the manipulator has no chalk holder travel sensor");
  }
};

class IoBus : public Device {
 public:
  /// Photo-eye at a station ("detection", "camera3d", "chalk"): a billet is present.
  virtual Result<bool> photoEye(const std::string& station) = 0;
  virtual Status setAlarm(const std::string& code, bool on) = 0;
};

/// Extends a 32-bit wrapping counter to 64 bits (counts may run either way; a step of more
/// than half the range between two reads is taken as a wrap the short way round).
class CounterUnwrapper {
 public:
  std::int64_t update(std::uint32_t raw);
  bool primed() const { return primed_; }

 private:
  bool primed_ = false;
  std::uint32_t last_ = 0;
  std::int64_t value_ = 0;
};

}  // namespace billetmark::hal

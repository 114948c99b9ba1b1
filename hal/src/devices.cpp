#include "hal/devices.hpp"

#include <chrono>
#include <thread>

namespace billetmark::hal {

namespace {
std::int64_t steadyNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}
}  // namespace

SteadyClock::SteadyClock() : t0_ns_(steadyNs()) {}
double SteadyClock::nowS() const { return (steadyNs() - t0_ns_) * 1e-9; }
void SteadyClock::waitUntil(double t_s) {
  const double dt = t_s - nowS();
  if (dt > 0) std::this_thread::sleep_for(std::chrono::duration<double>(dt));
}

const char* toString(Status s) {
  switch (s) {
    case Status::kOk: return "ok";
    case Status::kTimeout: return "timeout";
    case Status::kNotOpen: return "not_open";
    case Status::kNotStarted: return "not_started";
    case Status::kBusy: return "busy";
    case Status::kInvalidArgument: return "invalid_argument";
    case Status::kDeviceError: return "device_error";
    case Status::kUnsupported: return "unsupported";
  }
  return "?";
}

const char* toString(ManipulatorState s) {
  switch (s) {
    case ManipulatorState::kIdle: return "idle";
    case ManipulatorState::kMoving: return "moving";
    case ManipulatorState::kFault: return "fault";
  }
  return "?";
}

std::int64_t CounterUnwrapper::update(std::uint32_t raw) {
  if (!primed_) {
    primed_ = true;
    last_ = raw;
    value_ = raw;
    return value_;
  }
  // The difference modulo 2^32, read as signed: the short way round.
  const auto delta = static_cast<std::int32_t>(raw - last_);
  value_ += delta;
  last_ = raw;
  return value_;
}

}  // namespace billetmark::hal

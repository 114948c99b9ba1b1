// Recorded sessions and the `replay` devices (hal/session.hpp).
#include "hal/session.hpp"

#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

namespace billetmark::hal {
namespace fs = std::filesystem;

namespace {

std::string num(double v) {
  char b[40];
  std::snprintf(b, sizeof b, "%.17g", v);
  return b;
}

/// A message on one line of a tab-separated log.
std::string oneLine(std::string s) {
  for (char& c : s)
    if (c == '\t' || c == '\n' || c == '\r') c = ' ';
  return s;
}

std::string roleFile(Role r) { return std::string("calls_") + toString(r) + ".tsv"; }

/// One recorded call.
struct Call {
  double t = 0.0;        ///< clock at the call
  std::string kind;      ///< open, grab, moveTo, ...
  std::string args;
  int status = 0;
  std::string payload;   ///< what came back, per kind
  double t_after = 0.0;  ///< clock after the call
  long event = 0;        ///< clock events (reads and waits of the controller) before the call
  std::string message;
};

constexpr double kTimeEps = 1e-9;

// ------------------------------------------------------------------------------------------
// Recording
// ------------------------------------------------------------------------------------------

struct RecShared {
  std::string dir;
  Clock* clock = nullptr;
  std::string first_error;
  long frames = 0;
  long events = 0;  ///< the controller's reads and waits of the clock so far
  void fail(const std::string& e) {
    if (first_error.empty()) first_error = e;
  }
};

/// The log of one device.
struct RecLog {
  RecShared* sh = nullptr;
  std::ofstream out;
  std::string path;
  void open(RecShared* s, Role role, const std::string& name) {
    sh = s;
    path = (fs::path(s->dir) / roleFile(role)).string();
    out.open(path);
    if (!out) s->fail("cannot write " + path);
    out << "#name\t" << oneLine(name) << "\n";
  }
  void write(double t, const char* kind, const std::string& args, Status st, const std::string& payload,
             const std::string& message) {
    out << num(t) << '\t' << kind << '\t' << args << '\t' << static_cast<int>(st) << '\t' << payload << '\t'
        << num(sh->clock->nowS()) << '\t' << sh->events << '\t' << oneLine(message) << '\n';
    if (!out) sh->fail("cannot write " + path);
  }
};

/// The common calls of every device, recorded around `in`.
template <typename Base>
struct RecDevice : Base {
  Base* in = nullptr;
  RecLog log;
  const std::string& name() const override { return in->name(); }
  std::string lastError() const override { return in->lastError(); }
  Status note(double t, const char* kind, const std::string& args, Status s) {
    log.write(t, kind, args, s, "", s == Status::kOk ? std::string() : in->lastError());
    return s;
  }
  double now() const { return log.sh->clock->nowS(); }
  Status open() override {
    const double t = now();
    return note(t, "open", "", in->open());
  }
  Status close() override {
    const double t = now();
    return note(t, "close", "", in->close());
  }
  Status start() override {
    const double t = now();
    return note(t, "start", "", in->start());
  }
  Status stop() override {
    const double t = now();
    return note(t, "stop", "", in->stop());
  }
};

std::string countText(const std::optional<std::int64_t>& c) {
  return c ? "1 " + std::to_string(*c) : std::string("0 0");
}

struct RecCamera2D : RecDevice<Camera2D> {
  Role role;
  Status setTrigger(const Trigger2D& tr) override {
    const double t = now();
    return note(t, "setTrigger", std::to_string(static_cast<int>(tr.mode)) + " " + num(tr.every_mm), in->setTrigger(tr));
  }
  Status softwareTrigger() override {
    const double t = now();
    return note(t, "softwareTrigger", "", in->softwareTrigger());
  }
  Result<Frame2D> grab(double timeout_s) override {
    const double t = now();
    Result<Frame2D> r = in->grab(timeout_s);
    std::string payload;
    if (r.ok()) {
      const Frame2D& f = *r.value;
      std::string file = "-";
      if (!f.image.empty()) {
        file = "frames/" + std::string(toString(role)) + "_" + std::to_string(log.sh->frames++) + ".png";
        const std::string path = (fs::path(log.sh->dir) / file).string();
        bool ok = false;
        try {
          ok = cv::imwrite(path, f.image, {cv::IMWRITE_PNG_COMPRESSION, 1});
        } catch (const cv::Exception& e) {
          log.sh->fail("cannot write " + path + ": " + e.what());
        }
        if (!ok) log.sh->fail("cannot write " + path);
      }
      payload = std::to_string(f.frame_id) + " " + num(f.timestamp_s) + " " + countText(f.encoder_count) + " " + file;
    }
    log.write(t, "grab", num(timeout_s), r.status, payload, r.message);
    return r;
  }
};

struct RecCamera3D : RecDevice<Camera3D> {
  Status trigger() override {
    const double t = now();
    return note(t, "trigger", "", in->trigger());
  }
  Result<Frame3D> fetch(double timeout_s) override {
    const double t = now();
    Result<Frame3D> r = in->fetch(timeout_s);
    std::string payload;
    if (r.ok()) {
      const Frame3D& f = *r.value;
      const std::string stem = "frames/camera3d_" + std::to_string(log.sh->frames++);
      std::string depth_file = "-", intensity_file = "-";
      auto write = [&](const std::string& file, const cv::Mat& m) {
        const std::string path = (fs::path(log.sh->dir) / file).string();
        bool ok = false;
        try {
          ok = cv::imwrite(path, m, {cv::IMWRITE_PNG_COMPRESSION, 1});
        } catch (const cv::Exception& e) {
          log.sh->fail("cannot write " + path + ": " + e.what());
        }
        if (!ok) log.sh->fail("cannot write " + path);
      };
      if (f.width > 0 && f.height > 0 && f.depth.size() == static_cast<size_t>(f.width) * f.height) {
        depth_file = stem + "_depth.png";
        write(depth_file, cv::Mat(f.height, f.width, CV_16UC1, const_cast<std::uint16_t*>(f.depth.data())));
      }
      if (!f.intensity.empty()) {
        intensity_file = stem + "_intensity.png";
        write(intensity_file, f.intensity);
      }
      payload = std::to_string(f.width) + " " + std::to_string(f.height) + " " + num(f.depth_scale_m) + " " +
                num(f.intrinsics.fx_px) + " " + num(f.intrinsics.fy_px) + " " + num(f.intrinsics.cx_px) + " " +
                num(f.intrinsics.cy_px) + " " + num(f.timestamp_s) + " " + countText(f.encoder_count) + " " +
                depth_file + " " + intensity_file;
    }
    log.write(t, "fetch", num(timeout_s), r.status, payload, r.message);
    return r;
  }
};

struct RecEncoder : RecDevice<Encoder> {
  Result<EncoderSample> read() override {
    const double t = now();
    Result<EncoderSample> r = in->read();
    const std::string payload = r.ok() ? std::to_string(r.value->count) + " " + num(r.value->timestamp_s) : "";
    log.write(t, "read", "", r.status, payload, r.message);
    return r;
  }
  Result<EncoderLatch> latch() override {
    const double t = now();
    Result<EncoderLatch> r = in->latch();
    const std::string payload = r.ok() ? std::to_string(r.value->count) + (r.value->rising ? " 1 " : " 0 ") +
                                             std::to_string(r.value->sequence)
                                       : "";
    log.write(t, "latch", "", r.status, payload, r.message);
    return r;
  }
  double countsPerMm() const override { return in->countsPerMm(); }
};

struct RecManipulator : RecDevice<Manipulator> {
  Status moveTo(const Eigen::Vector3d& p, double speed) override {
    const double t = now();
    return note(t, "moveTo", num(p.x()) + " " + num(p.y()) + " " + num(p.z()) + " " + num(speed), in->moveTo(p, speed));
  }
  Status penDown() override {
    const double t = now();
    return note(t, "penDown", "", in->penDown());
  }
  Status penUp() override {
    const double t = now();
    return note(t, "penUp", "", in->penUp());
  }
  Status stopMotion() override {
    const double t = now();
    return note(t, "stopMotion", "", in->stopMotion());
  }
  Result<ManipulatorState> state() override {
    const double t = now();
    Result<ManipulatorState> r = in->state();
    log.write(t, "state", "", r.status, r.ok() ? std::to_string(static_cast<int>(*r.value)) : "", r.message);
    return r;
  }
  Result<ChalkReading> chalk() override {
    const double t = now();
    Result<ChalkReading> r = in->chalk();
    const std::string payload =
        r.ok() ? num(r.value->compression_m) + (r.value->bottomed_out ? " 1 " : " 0 ") + num(r.value->timestamp_s) : "";
    log.write(t, "chalk", "", r.status, payload, r.message);
    return r;
  }
};

struct RecIo : RecDevice<IoBus> {
  Result<bool> photoEye(const std::string& station) override {
    const double t = now();
    Result<bool> r = in->photoEye(station);
    log.write(t, "photoEye", oneLine(station), r.status, r.ok() ? (*r.value ? "1" : "0") : "", r.message);
    return r;
  }
  Status setAlarm(const std::string& code, bool on) override {
    const double t = now();
    return note(t, "setAlarm", oneLine(code) + (on ? " 1" : " 0"), in->setAlarm(code, on));
  }
};

/// Every read and wait of the controller's clock, in order: on the wall clock the time read
/// is what the controller decided by, and a replay must give it the same.
struct RecClock : Clock {
  Clock* in = nullptr;
  RecShared* sh = nullptr;
  mutable std::ofstream out;
  double nowS() const override {
    const double v = in->nowS();
    out << "now\t" << num(v) << '\n';
    ++sh->events;
    return v;
  }
  void waitUntil(double t_s) override {
    in->waitUntil(t_s);
    out << "wait\t" << num(t_s) << '\t' << num(in->nowS()) << '\n';
    ++sh->events;
  }
};

}  // namespace

struct SessionRecorder::Impl {
  RecShared shared;
  RecClock clock;
  AssembledDevices wrapped;
  std::vector<RecLog*> logs;
  bool finished = false;
};

SessionRecorder::SessionRecorder() : impl_(std::make_unique<Impl>()) {}
SessionRecorder::~SessionRecorder() {
  if (impl_ && !impl_->finished) finish();
}

std::unique_ptr<SessionRecorder> SessionRecorder::create(const std::string& dir, const AssembledDevices& d,
                                                         std::string& error) {
  if (!d.clock || !d.camera_a || !d.camera_b || !d.camera3d || !d.e1 || !d.e2 || !d.manipulator || !d.io) {
    error = "a session records every device of the line, and some are missing";
    return nullptr;
  }
  std::error_code ec;
  fs::create_directories(fs::path(dir) / "frames", ec);
  if (ec) {
    error = "cannot create " + (fs::path(dir) / "frames").string() + ": " + ec.message();
    return nullptr;
  }
  std::unique_ptr<SessionRecorder> r(new SessionRecorder());
  Impl& m = *r->impl_;
  m.shared.dir = dir;
  m.shared.clock = d.clock;
  m.clock.in = d.clock;
  m.clock.sh = &m.shared;
  const std::string clock_path = (fs::path(dir) / "clock.tsv").string();
  m.clock.out.open(clock_path);
  if (!m.clock.out) {
    error = "cannot write " + clock_path;
    return nullptr;
  }
  m.clock.out << "#start\t" << num(d.clock->nowS()) << "\n";
  m.wrapped.clock = &m.clock;
  auto wrap = [&](auto rec, auto* inner, Role role) {
    rec->in = inner;
    rec->log.open(&m.shared, role, inner->name());
    m.logs.push_back(&rec->log);
    auto* raw = rec.get();
    m.wrapped.owned.push_back(std::move(rec));
    return raw;
  };
  auto cam = [&](Camera2D* inner, Role role) {
    auto c = std::make_unique<RecCamera2D>();
    c->role = role;
    return wrap(std::move(c), inner, role);
  };
  m.wrapped.camera_a = cam(d.camera_a, Role::kCameraA);
  m.wrapped.camera_b = cam(d.camera_b, Role::kCameraB);
  m.wrapped.camera3d = wrap(std::make_unique<RecCamera3D>(), d.camera3d, Role::kCamera3D);
  m.wrapped.e1 = wrap(std::make_unique<RecEncoder>(), d.e1, Role::kE1);
  m.wrapped.e2 = wrap(std::make_unique<RecEncoder>(), d.e2, Role::kE2);
  // The encoders' scale is a property, not a call: it goes into the header.
  static_cast<RecEncoder*>(m.wrapped.e1)->log.out << "#counts_per_mm\t" << num(d.e1->countsPerMm()) << "\n";
  static_cast<RecEncoder*>(m.wrapped.e2)->log.out << "#counts_per_mm\t" << num(d.e2->countsPerMm()) << "\n";
  m.wrapped.manipulator = wrap(std::make_unique<RecManipulator>(), d.manipulator, Role::kManipulator);
  m.wrapped.io = wrap(std::make_unique<RecIo>(), d.io, Role::kIo);
  if (!m.shared.first_error.empty()) {
    error = m.shared.first_error;
    return nullptr;
  }
  return r;
}

AssembledDevices& SessionRecorder::devices() { return impl_->wrapped; }
long SessionRecorder::clockEvents() const { return impl_->shared.events; }

std::string SessionRecorder::finish() {
  Impl& m = *impl_;
  if (m.finished) return m.shared.first_error;
  m.finished = true;
  m.clock.out << "#end\t" << num(m.clock.in->nowS()) << "\n";
  m.clock.out.close();
  if (!m.clock.out) m.shared.fail("cannot write " + (fs::path(m.shared.dir) / "clock.tsv").string());
  for (RecLog* l : m.logs) {
    l->out.close();
    if (!l->out) m.shared.fail("cannot write " + l->path);
  }
  return m.shared.first_error;
}

// ------------------------------------------------------------------------------------------
// Replay
// ------------------------------------------------------------------------------------------

namespace {

struct ReplayShared {
  std::string dir;
  double now = 0.0;
  double start = 0.0, end = 0.0;
  /// The controller's clock events: a read (value) or a wait (asked, reached).
  struct ClockEvent {
    bool wait = false;
    double a = 0.0, b = 0.0;
  };
  std::vector<ClockEvent> events;
  size_t next_event = 0;
  long replayed = 0;  ///< calls (and clock events) answered in the recorded order
  long timed = 0;     ///< answered by the clock after a divergence
  bool clock_timed = false;  ///< the clock diverged: its events are no longer counted
  std::vector<std::string> details;  ///< the first divergence of each device and of the clock
  void diverge(const std::string& what) {
    if (details.size() < 10) details.push_back(what);
  }
};

std::string callText(const char* kind, const std::string& args, double t) {
  char b[64];
  std::snprintf(b, sizeof b, " at t = %.6f s", t);
  return std::string(kind) + "(" + args + ")" + b;
}

/// The recorded calls of one device, answered in order.
struct ReplayLog {
  ReplayShared* sh = nullptr;
  Role role = Role::kIo;
  std::string name;
  double counts_per_mm = 0.0;
  std::vector<Call> calls;
  size_t next = 0;

  bool timed = false;     ///< diverged: answering by the clock from here on
  size_t next_frame = 0;  ///< timed: the first recorded frame not handed out yet
  Call no_frame;          ///< timed: the answer when no recorded frame has come by now

  /// The recorded call that answers this one, or nullptr (nothing of this kind was recorded).
  /// In order while the controller asks what was recorded; after the first call that is not,
  /// by the clock: a frame is the next recorded one that had come by now, anything else the
  /// latest recorded answer of its kind at or before now (the first after, if none).
  const Call* take(const char* kind, const std::string& args) {
    const double t = sh->now;
    if (!timed) {
      if (next < calls.size()) {
        const Call& c = calls[next];
        if (c.kind == kind && c.args == args && c.event == static_cast<long>(sh->next_event)) {
          ++next;
          ++sh->replayed;
          sh->now = std::max(sh->now, c.t_after);
          return &c;
        }
        // The same call at the same time is out of order with the clock: it came after another
        // number of the clock's events (reads and waits) than it did in the recording.
        std::string order;
        if (c.kind == kind && c.args == args)
          order = sh->clock_timed ? " (the same call, out of order with the clock, which diverged before it)"
                                  : " (the same call, after " + std::to_string(sh->next_event) + " clock events here and " +
                                        std::to_string(c.event) + " in the recording)";
        sh->diverge(std::string(toString(role)) + ": call " + std::to_string(next + 1) + ": the controller asked " +
                    callText(kind, args, t) + ", the recording has " + callText(c.kind.c_str(), c.args, c.t) + order +
                    "; from here on it answers by the clock");
      } else {
        sh->diverge(std::string(toString(role)) + ": the controller asked " + callText(kind, args, t) +
                    " after the recording's last call; from here on it answers by the clock");
      }
      timed = true;
      next_frame = next;
    }
    ++sh->timed;
    const std::string k = kind;
    if (k == "grab" || k == "fetch") {
      // Each recorded call is looked at once: what is not a frame is passed over for good.
      while (next_frame < calls.size() && calls[next_frame].t <= t + kTimeEps) {
        const Call& c = calls[next_frame++];
        if (c.kind == k && c.status == static_cast<int>(Status::kOk)) return &c;
      }
      no_frame.kind = k;
      no_frame.status = static_cast<int>(Status::kTimeout);
      no_frame.message = "replay: no recorded frame had come by now";
      return &no_frame;
    }
    // Only the photo-eye's station tells answers of one kind apart.
    const std::string key = k == "photoEye" ? k + '\t' + args : k;
    if (by_kind.empty()) {
      for (size_t j = 0; j < calls.size(); ++j)
        by_kind[calls[j].kind == "photoEye" ? calls[j].kind + '\t' + calls[j].args : calls[j].kind].push_back(j);
    }
    const auto it = by_kind.find(key);
    if (it == by_kind.end()) return nullptr;
    const std::vector<size_t>& idx = it->second;
    const auto after = std::upper_bound(idx.begin(), idx.end(), t + kTimeEps,
                                        [&](double v, size_t j) { return v < calls[j].t; });
    return &calls[after == idx.begin() ? *after : *(after - 1)];
  }
  std::map<std::string, std::vector<size_t>> by_kind;  ///< timed: the calls of each kind, in time order
};

template <typename Base>
struct ReplayDevice : Base {
  ReplayLog log;
  std::string last_error;
  const std::string& name() const override { return log.name; }
  std::string lastError() const override { return last_error; }
  /// The recorded call, with its status and message kept for lastError().
  const Call* take(const char* kind, const std::string& args) {
    const Call* c = log.take(kind, args);
    last_error = c ? c->message : "replay: the recording has no " + std::string(kind) + " of " + toString(log.role) + " from here on";
    return c;
  }
  /// A call this build makes that a recording of an earlier one may not have: false (with
  /// last_error saying `what` is missing) when the recording has no `kind` call at all; the device
  /// then answers as one without that function did, and the replay keeps to the recording.
  bool recorded(const char* kind, const char* what) {
    auto [it, fresh] = recorded_kinds.try_emplace(kind, false);
    if (fresh)
      it->second = std::any_of(log.calls.begin(), log.calls.end(), [&](const Call& k) { return k.kind == kind; });
    if (!it->second)
      last_error = std::string("replay: the recording has no ") + what + " (recorded before they were read)";
    return it->second;
  }
  std::map<std::string, bool> recorded_kinds;  ///< recorded(), looked up once per kind
  Status status(const char* kind, const std::string& args = "") {
    const Call* c = take(kind, args);
    return c ? static_cast<Status>(c->status) : Status::kDeviceError;
  }
  Status open() override { return status("open"); }
  Status close() override { return status("close"); }
  Status start() override { return status("start"); }
  Status stop() override { return status("stop"); }
  template <typename T>
  Result<T> failed(const Call* c) {
    if (!c) return Result<T>::failure(Status::kDeviceError, last_error);
    return Result<T>::failure(static_cast<Status>(c->status), c->message);
  }
  /// The words of a payload, or an empty vector (the caller reports the malformed line).
  static std::vector<std::string> words(const std::string& s) {
    std::vector<std::string> w;
    std::istringstream in(s);
    for (std::string x; in >> x;) w.push_back(x);
    return w;
  }
  std::string bad(const Call& c) {
    last_error = "replay: malformed " + c.kind + " answer of " + toString(log.role) + ": " + c.payload;
    return last_error;
  }
};

bool toDouble(const std::string& s, double& v) {
  char* end = nullptr;
  v = std::strtod(s.c_str(), &end);
  return end && *end == '\0' && !s.empty();
}
bool toInt(const std::string& s, long long& v) {
  char* end = nullptr;
  v = std::strtoll(s.c_str(), &end, 10);
  return end && *end == '\0' && !s.empty();
}

struct ReplayCamera2D : ReplayDevice<Camera2D> {
  Status setTrigger(const Trigger2D& tr) override {
    return status("setTrigger", std::to_string(static_cast<int>(tr.mode)) + " " + num(tr.every_mm));
  }
  Status softwareTrigger() override { return status("softwareTrigger"); }
  Result<Frame2D> grab(double timeout_s) override {
    const Call* c = take("grab", num(timeout_s));
    if (!c || c->status != static_cast<int>(Status::kOk)) return failed<Frame2D>(c);
    const auto w = words(c->payload);
    Frame2D f;
    long long id = 0, has = 0, count = 0;
    if (w.size() != 5 || !toInt(w[0], id) || !toDouble(w[1], f.timestamp_s) || !toInt(w[2], has) ||
        !toInt(w[3], count))
      return Result<Frame2D>::failure(Status::kDeviceError, bad(*c));
    f.frame_id = static_cast<std::uint64_t>(id);
    if (has) f.encoder_count = count;
    if (w[4] != "-") {
      const std::string path = (fs::path(log.sh->dir) / w[4]).string();
      if (fs::exists(path)) f.image = cv::imread(path, cv::IMREAD_UNCHANGED);
      if (f.image.empty()) {
        last_error = "replay: cannot read " + path;
        return Result<Frame2D>::failure(Status::kDeviceError, last_error);
      }
    }
    return Result<Frame2D>::success(std::move(f));
  }
};

struct ReplayCamera3D : ReplayDevice<Camera3D> {
  Status trigger() override { return status("trigger"); }
  Result<Frame3D> fetch(double timeout_s) override {
    const Call* c = take("fetch", num(timeout_s));
    if (!c || c->status != static_cast<int>(Status::kOk)) return failed<Frame3D>(c);
    const auto w = words(c->payload);
    Frame3D f;
    long long width = 0, height = 0, has = 0, count = 0;
    if (w.size() != 12 || !toInt(w[0], width) || !toInt(w[1], height) || !toDouble(w[2], f.depth_scale_m) ||
        !toDouble(w[3], f.intrinsics.fx_px) || !toDouble(w[4], f.intrinsics.fy_px) ||
        !toDouble(w[5], f.intrinsics.cx_px) || !toDouble(w[6], f.intrinsics.cy_px) ||
        !toDouble(w[7], f.timestamp_s) || !toInt(w[8], has) || !toInt(w[9], count))
      return Result<Frame3D>::failure(Status::kDeviceError, bad(*c));
    f.width = static_cast<int>(width);
    f.height = static_cast<int>(height);
    if (has) f.encoder_count = count;
    if (w[10] != "-") {
      const std::string path = (fs::path(log.sh->dir) / w[10]).string();
      const cv::Mat d = fs::exists(path) ? cv::imread(path, cv::IMREAD_UNCHANGED) : cv::Mat();
      if (d.type() != CV_16UC1 || d.cols != f.width || d.rows != f.height) {
        last_error = "replay: cannot read " + path + " as a " + std::to_string(f.width) + " x " +
                     std::to_string(f.height) + " 16-bit depth image";
        return Result<Frame3D>::failure(Status::kDeviceError, last_error);
      }
      f.depth.assign(d.ptr<std::uint16_t>(), d.ptr<std::uint16_t>() + d.total());
    }
    if (w[11] != "-") {
      const std::string path = (fs::path(log.sh->dir) / w[11]).string();
      if (fs::exists(path)) f.intensity = cv::imread(path, cv::IMREAD_UNCHANGED);
      if (f.intensity.empty()) {
        last_error = "replay: cannot read " + path;
        return Result<Frame3D>::failure(Status::kDeviceError, last_error);
      }
    }
    return Result<Frame3D>::success(std::move(f));
  }
};

struct ReplayEncoder : ReplayDevice<Encoder> {
  Result<EncoderSample> read() override {
    const Call* c = take("read", "");
    if (!c || c->status != static_cast<int>(Status::kOk)) return failed<EncoderSample>(c);
    const auto w = words(c->payload);
    EncoderSample s;
    long long count = 0;
    if (w.size() != 2 || !toInt(w[0], count) || !toDouble(w[1], s.timestamp_s))
      return Result<EncoderSample>::failure(Status::kDeviceError, bad(*c));
    s.count = count;
    return Result<EncoderSample>::success(s);
  }
  Result<EncoderLatch> latch() override {
    if (!recorded("latch", "latched counts")) return Result<EncoderLatch>::failure(Status::kUnsupported, last_error);
    const Call* c = take("latch", "");
    if (!c || c->status != static_cast<int>(Status::kOk)) return failed<EncoderLatch>(c);
    const auto w = words(c->payload);
    EncoderLatch l;
    long long count = 0, rising = 0, seq = 0;
    if (w.size() != 3 || !toInt(w[0], count) || !toInt(w[1], rising) || rising < 0 || rising > 1 || !toInt(w[2], seq) ||
        seq < 0)
      return Result<EncoderLatch>::failure(Status::kDeviceError, bad(*c));
    l.count = count;
    l.rising = rising == 1;
    l.sequence = static_cast<std::uint64_t>(seq);
    return Result<EncoderLatch>::success(l);
  }
  double countsPerMm() const override { return log.counts_per_mm; }
};

struct ReplayManipulator : ReplayDevice<Manipulator> {
  Status moveTo(const Eigen::Vector3d& p, double speed) override {
    return status("moveTo", num(p.x()) + " " + num(p.y()) + " " + num(p.z()) + " " + num(speed));
  }
  Status penDown() override { return status("penDown"); }
  Status penUp() override { return status("penUp"); }
  Status stopMotion() override { return status("stopMotion"); }
  Result<ManipulatorState> state() override {
    const Call* c = take("state", "");
    if (!c || c->status != static_cast<int>(Status::kOk)) return failed<ManipulatorState>(c);
    long long v = 0;
    if (!toInt(c->payload, v) || v < 0 || v > static_cast<int>(ManipulatorState::kFault))
      return Result<ManipulatorState>::failure(Status::kDeviceError, bad(*c));
    return Result<ManipulatorState>::success(static_cast<ManipulatorState>(v));
  }
  Result<ChalkReading> chalk() override {
    if (!recorded("chalk", "chalk holder readings")) return Result<ChalkReading>::failure(Status::kUnsupported, last_error);
    const Call* c = take("chalk", "");
    if (!c || c->status != static_cast<int>(Status::kOk)) return failed<ChalkReading>(c);
    const auto w = words(c->payload);
    ChalkReading r;
    long long bottomed = 0;
    if (w.size() != 3 || !toDouble(w[0], r.compression_m) || !toInt(w[1], bottomed) || bottomed < 0 || bottomed > 1 ||
        !toDouble(w[2], r.timestamp_s) || !std::isfinite(r.compression_m) || r.compression_m < 0)
      return Result<ChalkReading>::failure(Status::kDeviceError, bad(*c));
    r.bottomed_out = bottomed == 1;
    return Result<ChalkReading>::success(r);
  }
};

struct ReplayIo : ReplayDevice<IoBus> {
  Result<bool> photoEye(const std::string& station) override {
    const Call* c = take("photoEye", oneLine(station));
    if (!c || c->status != static_cast<int>(Status::kOk)) return failed<bool>(c);
    if (c->payload != "0" && c->payload != "1") return Result<bool>::failure(Status::kDeviceError, bad(*c));
    return Result<bool>::success(c->payload == "1");
  }
  Status setAlarm(const std::string& code, bool on) override {
    return status("setAlarm", oneLine(code) + (on ? " 1" : " 0"));
  }
};

struct ReplayClock : Clock {
  ReplayShared* sh = nullptr;
  mutable bool timed = false;  ///< diverged: the clock is no longer the recording's
  /// The next recorded event, if it is of this kind and the clock still follows the recording.
  const ReplayShared::ClockEvent* next(bool wait) const {
    if (timed || sh->next_event >= sh->events.size() || sh->events[sh->next_event].wait != wait) return nullptr;
    return &sh->events[sh->next_event];
  }
  void diverge(const char* asked, double t_s) const {
    if (!timed) {
      char b[240];
      if (sh->next_event < sh->events.size()) {
        const ReplayShared::ClockEvent& e = sh->events[sh->next_event];
        if (e.wait) {
          std::snprintf(b, sizeof b, "clock: event %zu: the controller %s t = %.6f s, the recording waited until %.6f s",
                        sh->next_event + 1, asked, t_s, e.a);
        } else {
          std::snprintf(b, sizeof b, "clock: event %zu: the controller %s t = %.6f s, the recording read the time",
                        sh->next_event + 1, asked, t_s);
        }
      } else {
        std::snprintf(b, sizeof b, "clock: the controller %s t = %.6f s after the recording's end", asked, t_s);
      }
      sh->diverge(std::string(b) + "; from here on the clock goes where it is asked");
      timed = true;
      sh->clock_timed = true;
    }
    ++sh->timed;
  }
  double nowS() const override {
    if (const auto* e = next(false)) {
      ++sh->next_event;
      ++sh->replayed;
      sh->now = std::max(sh->now, e->a);
      return e->a;
    }
    diverge("read the time at", sh->now);
    return sh->now;
  }
  void waitUntil(double t_s) override {
    if (const auto* e = next(true); e && std::abs(e->a - t_s) <= kTimeEps) {
      ++sh->next_event;
      ++sh->replayed;
      sh->now = std::max(sh->now, e->b);
      return;
    }
    diverge("waited until", t_s);
    sh->now = std::max(sh->now, t_s);
  }
};

/// Splits a line on tabs.
std::vector<std::string> fields(const std::string& line) {
  std::vector<std::string> f;
  size_t a = 0;
  while (true) {
    const size_t b = line.find('\t', a);
    f.push_back(line.substr(a, b == std::string::npos ? std::string::npos : b - a));
    if (b == std::string::npos) break;
    a = b + 1;
  }
  return f;
}

std::string readCalls(const std::string& path, ReplayLog& log) {
  std::ifstream in(path);
  if (!in) return "cannot read " + path + " (not a recorded session?)";
  std::string line;
  int n = 0;
  bool named = false;
  while (std::getline(in, line)) {
    ++n;
    const std::string where = path + ":" + std::to_string(n) + ": ";
    if (line.empty()) continue;
    const auto f = fields(line);
    if (line[0] == '#') {
      if (f.size() != 2) return where + "malformed header";
      if (f[0] == "#name") {
        log.name = f[1];
        named = true;
      } else if (f[0] == "#counts_per_mm") {
        if (!toDouble(f[1], log.counts_per_mm) || !(log.counts_per_mm > 0)) return where + "counts_per_mm must be > 0";
      } else {
        return where + "unknown header " + f[0];
      }
      continue;
    }
    Call c;
    long long st = 0, ev = 0;
    if (f.size() != 8 || !toDouble(f[0], c.t) || !toInt(f[3], st) || !toDouble(f[5], c.t_after) ||
        !toInt(f[6], ev) || ev < 0 || !std::isfinite(c.t) || !std::isfinite(c.t_after))
      return where +
             "expected 8 tab-separated fields: t, call, arguments, status, answer, t after, clock events before, "
             "message";
    if (st < 0 || st > static_cast<int>(Status::kUnsupported)) return where + "unknown status " + f[3];
    if (!log.calls.empty() && c.t < log.calls.back().t) return where + "time goes back";
    c.kind = f[1];
    c.args = f[2];
    c.status = static_cast<int>(st);
    c.payload = f[4];
    c.event = ev;
    c.message = f[7];
    log.calls.push_back(std::move(c));
  }
  if (!named) return path + ": no #name header (not a recorded session?)";
  return {};
}

}  // namespace

struct SessionReplay::Impl {
  ReplayShared shared;
  ReplayClock clock;
  AssembledDevices devices;
  std::vector<ReplayLog*> logs;
};

SessionReplay::SessionReplay() : impl_(std::make_unique<Impl>()) {}
SessionReplay::~SessionReplay() = default;

std::unique_ptr<SessionReplay> SessionReplay::open(const std::string& dir, std::string& error) {
  std::unique_ptr<SessionReplay> r(new SessionReplay());
  Impl& m = *r->impl_;
  m.shared.dir = dir;
  {
    const std::string path = (fs::path(dir) / "clock.tsv").string();
    std::ifstream in(path);
    if (!in) {
      error = "cannot read " + path + " (not a recorded session?)";
      return nullptr;
    }
    std::string line;
    int n = 0;
    bool have_start = false, have_end = false;
    while (std::getline(in, line)) {
      ++n;
      if (line.empty()) continue;
      const auto f = fields(line);
      double a = 0, b = 0;
      const std::string where = path + ":" + std::to_string(n) + ": ";
      if (f[0] == "#start" && f.size() == 2 && toDouble(f[1], a)) {
        m.shared.start = a;
        have_start = true;
      } else if (f[0] == "#end" && f.size() == 2 && toDouble(f[1], a)) {
        m.shared.end = a;
        have_end = true;
      } else if (f.size() == 2 && f[0] == "now" && toDouble(f[1], a) && std::isfinite(a)) {
        m.shared.events.push_back({false, a, a});
      } else if (f.size() == 3 && f[0] == "wait" && toDouble(f[1], a) && toDouble(f[2], b) && std::isfinite(a) &&
                 std::isfinite(b)) {
        m.shared.events.push_back({true, a, b});
      } else {
        error = where + "expected now (time read), wait (asked, reached), #start or #end";
        return nullptr;
      }
    }
    if (!have_start || !have_end) {
      error = path + ": no " + std::string(have_start ? "#end" : "#start") +
              " line (the recording did not finish: was the run stopped?)";
      return nullptr;
    }
  }
  m.shared.now = m.shared.start;
  m.clock.sh = &m.shared;
  m.devices.clock = &m.clock;
  std::string err;
  auto load = [&](auto dev, Role role) {
    dev->log.sh = &m.shared;
    dev->log.role = role;
    if (err.empty()) err = readCalls((fs::path(dir) / roleFile(role)).string(), dev->log);
    m.logs.push_back(&dev->log);
    auto* raw = dev.get();
    m.devices.owned.push_back(std::move(dev));
    return raw;
  };
  m.devices.camera_a = load(std::make_unique<ReplayCamera2D>(), Role::kCameraA);
  m.devices.camera_b = load(std::make_unique<ReplayCamera2D>(), Role::kCameraB);
  m.devices.camera3d = load(std::make_unique<ReplayCamera3D>(), Role::kCamera3D);
  auto* e1 = load(std::make_unique<ReplayEncoder>(), Role::kE1);
  auto* e2 = load(std::make_unique<ReplayEncoder>(), Role::kE2);
  m.devices.e1 = e1;
  m.devices.e2 = e2;
  m.devices.manipulator = load(std::make_unique<ReplayManipulator>(), Role::kManipulator);
  m.devices.io = load(std::make_unique<ReplayIo>(), Role::kIo);
  if (err.empty() && !(e1->log.counts_per_mm > 0 && e2->log.counts_per_mm > 0))
    err = (fs::path(dir) / roleFile(e1->log.counts_per_mm > 0 ? Role::kE2 : Role::kE1)).string() +
          ": no #counts_per_mm header";
  if (!err.empty()) {
    error = err;
    return nullptr;
  }
  return r;
}

AssembledDevices& SessionReplay::devices() { return impl_->devices; }
double SessionReplay::startS() const { return impl_->shared.start; }
double SessionReplay::endS() const { return impl_->shared.end; }
long SessionReplay::clockEvents() const { return static_cast<long>(impl_->shared.next_event); }
long SessionReplay::callsReplayed() const { return impl_->shared.replayed; }
long SessionReplay::callsDiverged() const { return impl_->shared.timed; }
std::vector<std::string> SessionReplay::divergences() const { return impl_->shared.details; }

std::vector<std::string> SessionReplay::unreplayed() const {
  std::vector<std::string> out;
  const ReplayShared& sh = impl_->shared;
  if (!impl_->clock.timed && sh.next_event < sh.events.size())
    out.push_back("clock: " + std::to_string(sh.events.size() - sh.next_event) + " reads and waits");
  for (const ReplayLog* l : impl_->logs) {
    // A device that diverged left the recorded order: what it did not ask for says nothing.
    if (!l->timed && l->next < l->calls.size())
      out.push_back(std::string(toString(l->role)) + ": " + std::to_string(l->calls.size() - l->next) + " calls, from " +
                    callText(l->calls[l->next].kind.c_str(), l->calls[l->next].args, l->calls[l->next].t));
  }
  return out;
}

}  // namespace billetmark::hal

// The `modbus` backend: encoders, the line's I/O and the robot cell's controller over Modbus TCP
// (libmodbus). Settings:
// hal/plant_backends.hpp. Each device keeps one connection; a request that fails other than by
// timing out drops it, and the next request connects again.
#include <modbus/modbus.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "hal/plant_backends.hpp"
#include "settings.hpp"

namespace billetmark::hal {
namespace {

/// The connection settings every modbus device has.
struct Endpoint {
  std::string address;
  int port = 502;
  int unit = 1;
  double timeout_s = 0.1;

  static Endpoint read(detail::Settings& s) {
    Endpoint e;
    e.address = s.requiredText("address");
    e.port = s.integer("port", 1, 65535, 502);
    e.unit = s.integer("unit", 0, 247, 1);
    e.timeout_s = s.number("timeout_ms", 1.0, 60000.0, 100.0) * 1e-3;
    return e;
  }
  std::string where() const { return address + ":" + std::to_string(port) + " unit " + std::to_string(unit); }
};

/// One Modbus TCP connection, opened on demand.
class Connection {
 public:
  explicit Connection(Endpoint e) : ep_(std::move(e)) {}
  ~Connection() { drop(); }
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  /// Connected, or why not.
  Status connect(std::string& why) {
    if (ctx_) return Status::kOk;
    ctx_ = modbus_new_tcp_pi(ep_.address.c_str(), std::to_string(ep_.port).c_str());
    if (!ctx_) {
      why = "cannot make a Modbus TCP context for " + ep_.where() + ": " + modbus_strerror(errno);
      return Status::kInvalidArgument;
    }
    const auto sec = static_cast<std::uint32_t>(ep_.timeout_s);
    const auto usec = static_cast<std::uint32_t>(std::lround((ep_.timeout_s - sec) * 1e6));
    modbus_set_response_timeout(ctx_, sec, usec);
    modbus_set_byte_timeout(ctx_, sec, usec);
    if (modbus_set_slave(ctx_, ep_.unit) == -1 || modbus_connect(ctx_) == -1) {
      const int err = errno;
      why = "cannot connect to " + ep_.where() + ": " + modbus_strerror(err);
      drop();
      return err == ETIMEDOUT ? Status::kTimeout : Status::kDeviceError;
    }
    return Status::kOk;
  }
  void drop() {
    if (ctx_) {
      modbus_close(ctx_);
      modbus_free(ctx_);
      ctx_ = nullptr;
    }
  }
  /// After a failed request (rc == -1): the status, the message, and the connection dropped
  /// unless the device only took too long (a late reply is flushed).
  Status failed(const std::string& what, std::string& why) {
    const int err = errno;
    why = what + " at " + ep_.where() + ": " + modbus_strerror(err);
    if (err == ETIMEDOUT) {
      if (ctx_) modbus_flush(ctx_);
      return Status::kTimeout;
    }
    drop();
    return Status::kDeviceError;
  }
  modbus_t* ctx() { return ctx_; }

 private:
  Endpoint ep_;
  modbus_t* ctx_ = nullptr;
};

/// The life cycle of every modbus device (`Interface`: Encoder, Manipulator or IoBus): open
/// connects, start arms.
template <class Interface>
class ModbusDevice : public Interface {
 public:
  const std::string& name() const override { return name_; }
  std::string lastError() const override {
    std::lock_guard<std::mutex> lock(mu_);
    return last_error_;
  }
  Status open() override {
    std::lock_guard<std::mutex> lock(mu_);
    std::string why;
    const Status s = conn_.connect(why);
    open_ = s == Status::kOk;
    last_error_ = why;
    return s;
  }
  Status close() override {
    std::lock_guard<std::mutex> lock(mu_);
    conn_.drop();
    open_ = started_ = false;
    return Status::kOk;
  }
  Status start() override {
    std::lock_guard<std::mutex> lock(mu_);
    if (!open_) return Status::kNotOpen;
    started_ = true;
    return Status::kOk;
  }
  Status stop() override {
    std::lock_guard<std::mutex> lock(mu_);
    started_ = false;
    return Status::kOk;
  }

 protected:
  ModbusDevice(std::string name, Endpoint ep, Clock* clock) : name_(std::move(name)), conn_(std::move(ep)), clock_(clock) {}
  /// Open and started, connected again if a failure dropped the link; else why not.
  Status ready(std::string& why) {
    if (!open_) {
      why = name_ + ": open() first";
      return Status::kNotOpen;
    }
    if (!started_) {
      why = name_ + ": start() first";
      return Status::kNotStarted;
    }
    return conn_.connect(why);
  }
  double now() const { return clock_ ? clock_->nowS() : 0.0; }

  std::string name_;
  Connection conn_;
  Clock* clock_ = nullptr;
  mutable std::mutex mu_;
  bool open_ = false, started_ = false;
  std::string last_error_;
};

class ModbusEncoder final : public ModbusDevice<Encoder> {
 public:
  struct Config {
    int reg = 0;
    bool input = true;
    bool high_first = true;
    double counts_per_mm = 0.0;
    int latch_reg = -1;  ///< first of the latch's 3 registers; -1: the device latches nothing
  };
  ModbusEncoder(std::string name, Endpoint ep, Config c, Clock* clock)
      : ModbusDevice(std::move(name), std::move(ep), clock), cfg_(c) {}
  double countsPerMm() const override { return cfg_.counts_per_mm; }

  Result<EncoderSample> read() override {
    std::lock_guard<std::mutex> lock(mu_);
    std::string why;
    if (const Status s = ready(why); s != Status::kOk) return Result<EncoderSample>::failure(s, why);
    std::uint16_t regs[2] = {0, 0};
    const int rc = cfg_.input ? modbus_read_input_registers(conn_.ctx(), cfg_.reg, 2, regs)
                              : modbus_read_registers(conn_.ctx(), cfg_.reg, 2, regs);
    if (rc == -1) {
      const std::string what = name_ + ": reading registers " + std::to_string(cfg_.reg) + "-" + std::to_string(cfg_.reg + 1);
      const Status s = conn_.failed(what, why);
      return Result<EncoderSample>::failure(s, why);
    }
    if (rc != 2)
      return Result<EncoderSample>::failure(Status::kDeviceError,
                                            name_ + ": the device returned " + std::to_string(rc) + " registers, not 2");
    EncoderSample e;
    e.count = unwrap_.update(join(regs));
    e.timestamp_s = now();
    last_count_ = e.count;
    return Result<EncoderSample>::success(e);
  }

  Result<EncoderLatch> latch() override {
    if (cfg_.latch_reg < 0) return Encoder::latch();
    std::lock_guard<std::mutex> lock(mu_);
    std::string why;
    if (const Status s = ready(why); s != Status::kOk) return Result<EncoderLatch>::failure(s, why);
    std::uint16_t regs[3] = {0, 0, 0};
    const int rc = cfg_.input ? modbus_read_input_registers(conn_.ctx(), cfg_.latch_reg, 3, regs)
                              : modbus_read_registers(conn_.ctx(), cfg_.latch_reg, 3, regs);
    if (rc == -1) {
      const std::string what =
          name_ + ": reading latch registers " + std::to_string(cfg_.latch_reg) + "-" + std::to_string(cfg_.latch_reg + 2);
      const Status s = conn_.failed(what, why);
      return Result<EncoderLatch>::failure(s, why);
    }
    if (rc != 3)
      return Result<EncoderLatch>::failure(Status::kDeviceError,
                                           name_ + ": the device returned " + std::to_string(rc) + " latch registers, not 3");
    // The edge word: bits 0-14 the device's edge number (0 until its first edge), bit 15 set
    // for a rising edge. Any new number is a new edge (edges between two reads are not counted).
    // Edge number 0 after others: the module started again, and holds no edge.
    const std::uint16_t edge = regs[2] & 0x7fff;
    if (edge != 0 && edge != last_edge_) ++sequence_;
    last_edge_ = edge;
    EncoderLatch l;
    l.sequence = edge == 0 ? 0 : sequence_;
    l.rising = (regs[2] & 0x8000) != 0;
    // The 32-bit latched count, taken the short way round from the last count read.
    const std::uint32_t raw = join(regs);
    l.count = unwrap_.primed() ? last_count_ + static_cast<std::int32_t>(raw - static_cast<std::uint32_t>(last_count_))
                               : static_cast<std::int64_t>(raw);
    return Result<EncoderLatch>::success(l);
  }

 private:
  std::uint32_t join(const std::uint16_t* regs) const {
    const std::uint32_t hi = cfg_.high_first ? regs[0] : regs[1];
    const std::uint32_t lo = cfg_.high_first ? regs[1] : regs[0];
    return (hi << 16) | lo;
  }
  Config cfg_;
  CounterUnwrapper unwrap_;
  std::int64_t last_count_ = 0;   ///< the last count read (unwrapped)
  std::uint16_t last_edge_ = 0;   ///< the edge number the latch read last
  std::uint64_t sequence_ = 0;    ///< edges seen by the latch's reads
};

class ModbusIo final : public ModbusDevice<IoBus> {
 public:
  ModbusIo(std::string name, Endpoint ep, std::map<std::string, int> eyes, std::map<std::string, int> alarms,
           Clock* clock)
      : ModbusDevice(std::move(name), std::move(ep), clock), eyes_(std::move(eyes)), alarms_(std::move(alarms)) {}

  Result<bool> photoEye(const std::string& station) override {
    std::lock_guard<std::mutex> lock(mu_);
    const auto it = eyes_.find(station);
    if (it == eyes_.end())
      return Result<bool>::failure(Status::kInvalidArgument,
                                   name_ + ": no photo-eye for station '" + station + "' (set eye_" + station + ")");
    std::string why;
    if (const Status s = ready(why); s != Status::kOk) return Result<bool>::failure(s, why);
    std::uint8_t bit = 0;
    if (modbus_read_input_bits(conn_.ctx(), it->second, 1, &bit) != 1) {
      const Status s = conn_.failed(name_ + ": reading discrete input " + std::to_string(it->second), why);
      return Result<bool>::failure(s, why);
    }
    return Result<bool>::success(bit != 0);
  }

  Status setAlarm(const std::string& code, bool on) override {
    std::lock_guard<std::mutex> lock(mu_);
    const auto it = alarms_.find(code);
    if (it == alarms_.end()) {
      last_error_ = name_ + ": no coil for alarm '" + code + "' (set alarm_" + code + ")";
      return Status::kInvalidArgument;
    }
    std::string why;
    Status s = ready(why);
    if (s == Status::kOk && modbus_write_bit(conn_.ctx(), it->second, on ? 1 : 0) != 1)
      s = conn_.failed(name_ + ": writing coil " + std::to_string(it->second) + " (alarm " + code + ")", why);
    last_error_ = s == Status::kOk ? std::string() : why;
    return s;
  }

 private:
  std::map<std::string, int> eyes_, alarms_;
};

/// The manipulator's controller (a robot cell's PLC) through a register map of its own
/// (hal/plant_backends.hpp): a command block written at once, a status block read back.
class ModbusManipulator final : public ModbusDevice<Manipulator> {
 public:
  struct Config {
    int command_reg = 0;  ///< holding: x, y, z, speed (float32 pairs, mm, mm/s), command, sequence
    int status_reg = 0;   ///< input: state, sequence taken, fault code
    int chalk_reg = -1;   ///< input: holder compression (0.01 mm), bottomed out (0/1); -1: none
    bool high_first = true;
  };
  enum Command : std::uint16_t { kMove = 1, kPenDown = 2, kPenUp = 3, kStop = 4 };

  ModbusManipulator(std::string name, Endpoint ep, Config c, Clock* clock)
      : ModbusDevice(std::move(name), std::move(ep), clock), cfg_(c) {}

  Status moveTo(const Eigen::Vector3d& target_m, double speed_m_s) override {
    std::lock_guard<std::mutex> lock(mu_);
    if (!target_m.allFinite() || !std::isfinite(speed_m_s) || speed_m_s <= 0.0) {
      last_error_ = name_ + ": a move needs a finite target and a speed > 0";
      return Status::kInvalidArgument;
    }
    std::uint16_t regs[10];
    const double v[4] = {target_m.x() * 1e3, target_m.y() * 1e3, target_m.z() * 1e3, speed_m_s * 1e3};
    for (int i = 0; i < 4; ++i) putFloat(static_cast<float>(v[i]), regs + 2 * i);
    return send(kMove, regs, 8);
  }
  Status penDown() override {
    std::lock_guard<std::mutex> lock(mu_);
    return send(kPenDown, nullptr, 0);
  }
  Status penUp() override {
    std::lock_guard<std::mutex> lock(mu_);
    return send(kPenUp, nullptr, 0);
  }
  Status stopMotion() override {
    std::lock_guard<std::mutex> lock(mu_);
    return send(kStop, nullptr, 0, /*even_if_pending=*/true);
  }

  Result<ManipulatorState> state() override {
    std::lock_guard<std::mutex> lock(mu_);
    std::string why;
    std::uint16_t st[3];
    if (const Status s = readStatus(st, why); s != Status::kOk) return Result<ManipulatorState>::failure(s, why);
    if (st[1] != seq_) return Result<ManipulatorState>::success(ManipulatorState::kMoving);  // not taken yet
    switch (st[0]) {
      case 0: return Result<ManipulatorState>::success(ManipulatorState::kIdle);
      case 1: return Result<ManipulatorState>::success(ManipulatorState::kMoving);
      case 2:
        return Result<ManipulatorState>{Status::kOk, name_ + ": fault code " + std::to_string(st[2]),
                                        ManipulatorState::kFault};
      default:
        return Result<ManipulatorState>::failure(Status::kDeviceError,
                                                 name_ + ": state register holds " + std::to_string(st[0]) +
                                                     " (0 idle, 1 moving, 2 fault)");
    }
  }

  Result<ChalkReading> chalk() override {
    if (cfg_.chalk_reg < 0) return Manipulator::chalk();
    std::lock_guard<std::mutex> lock(mu_);
    std::string why;
    if (const Status s = ready(why); s != Status::kOk) return Result<ChalkReading>::failure(s, why);
    std::uint16_t r[2];
    if (modbus_read_input_registers(conn_.ctx(), cfg_.chalk_reg, 2, r) != 2) {
      const Status s = conn_.failed(name_ + ": reading chalk registers " + std::to_string(cfg_.chalk_reg) + "-" +
                                        std::to_string(cfg_.chalk_reg + 1),
                                    why);
      return Result<ChalkReading>::failure(s, why);
    }
    if (r[1] > 1)
      return Result<ChalkReading>::failure(Status::kDeviceError, name_ + ": chalk bottomed-out register holds " +
                                                                     std::to_string(r[1]) + " (0 or 1)");
    ChalkReading c;
    c.compression_m = r[0] * 1e-5;
    c.bottomed_out = r[1] == 1;
    c.timestamp_s = now();
    return Result<ChalkReading>::success(c);
  }

 private:
  void putFloat(float f, std::uint16_t* w) const {
    std::uint32_t u = 0;
    std::memcpy(&u, &f, sizeof u);
    const auto hi = static_cast<std::uint16_t>(u >> 16), lo = static_cast<std::uint16_t>(u & 0xFFFFu);
    w[0] = cfg_.high_first ? hi : lo;
    w[1] = cfg_.high_first ? lo : hi;
  }
  Status readStatus(std::uint16_t* st, std::string& why) {
    if (const Status s = ready(why); s != Status::kOk) return s;
    if (modbus_read_input_registers(conn_.ctx(), cfg_.status_reg, 3, st) != 3)
      return conn_.failed(name_ + ": reading status registers " + std::to_string(cfg_.status_reg) + "-" +
                              std::to_string(cfg_.status_reg + 2),
                          why);
    return Status::kOk;
  }
  /// Writes `n` registers of arguments (at the block's start) and then the command with the
  /// next sequence number, in one request. Busy while the controller has not taken the last
  /// command (a stop goes anyway).
  Status send(Command c, const std::uint16_t* args, int n, bool even_if_pending = false) {
    std::string why;
    Status s = Status::kOk;
    if (seq_ != 0 && !even_if_pending) {
      std::uint16_t st[3];
      s = readStatus(st, why);
      if (s == Status::kOk && st[1] != seq_) {
        why = name_ + ": the controller has not taken command " + std::to_string(seq_) + " yet";
        s = Status::kBusy;
      }
    } else {
      s = ready(why);
    }
    if (s == Status::kOk) {
      const std::uint16_t next = static_cast<std::uint16_t>(seq_ == 0xFFFF ? 1 : seq_ + 1);
      std::uint16_t regs[10] = {};
      for (int i = 0; i < n; ++i) regs[i] = args[i];
      regs[8] = c;
      regs[9] = next;
      // The arguments keep their registers; a command without any writes only its own two.
      const int first = n > 0 ? 0 : 8;
      if (modbus_write_registers(conn_.ctx(), cfg_.command_reg + first, 10 - first, regs + first) != 10 - first) {
        s = conn_.failed(name_ + ": writing command registers", why);
      } else {
        seq_ = next;
      }
    }
    last_error_ = s == Status::kOk ? std::string() : why;
    return s;
  }

  Config cfg_;
  std::uint16_t seq_ = 0;  ///< the last command's sequence number (0: none sent)
};

DeviceHandle makeModbus(const BackendContext& ctx, std::string& error) {
  detail::Settings s(ctx.choice.settings);
  const Endpoint ep = Endpoint::read(s);
  const std::string name = std::string(toString(ctx.role)) + " (modbus " + ep.address + ")";
  std::unique_ptr<Device> dev;
  if (ctx.role == Role::kE1 || ctx.role == Role::kE2) {
    ModbusEncoder::Config c;
    c.reg = s.requiredInteger("register", 0, 65534);
    c.input = s.choice("register_type", {"input", "holding"}) == "input";
    c.high_first = s.choice("word_order", {"high_first", "low_first"}) == "high_first";
    c.counts_per_mm = s.requiredNumber("counts_per_mm", 1e-6, 1e9);
    c.latch_reg = s.integer("latch_register", 0, 65533, -1);
    if (c.latch_reg >= 0 && c.latch_reg <= c.reg + 1 && c.reg <= c.latch_reg + 2)
      s.fail("latch_register: " + std::to_string(c.latch_reg) + "-" + std::to_string(c.latch_reg + 2) +
             " overlaps the count's registers " + std::to_string(c.reg) + "-" + std::to_string(c.reg + 1));
    s.refuseUnknown("modbus");
    if (s.ok()) dev = std::make_unique<ModbusEncoder>(name, ep, c, ctx.clock);
  } else if (ctx.role == Role::kManipulator) {
    ModbusManipulator::Config c;
    c.command_reg = s.integer("command_register", 0, 65535 - 9, 0);
    c.status_reg = s.integer("status_register", 0, 65535 - 2, 0);
    c.chalk_reg = s.integer("chalk_register", 0, 65535 - 1, -1);
    c.high_first = s.choice("word_order", {"high_first", "low_first"}) == "high_first";
    s.refuseUnknown("modbus");
    if (s.ok()) dev = std::make_unique<ModbusManipulator>(name, ep, c, ctx.clock);
  } else {
    std::map<std::string, int> eyes, alarms;
    for (const std::string& st : s.withPrefix("eye_")) {
      if (st != "detection" && st != "camera3d" && st != "chalk")
        s.fail("eye_" + st + ": no station '" + st + "' (detection, camera3d, chalk)");
      eyes[st] = s.integer("eye_" + st, 0, 65535, 0);
    }
    for (const std::string& code : s.withPrefix("alarm_")) alarms[code] = s.integer("alarm_" + code, 0, 65535, 0);
    s.refuseUnknown("modbus");
    if (s.ok()) dev = std::make_unique<ModbusIo>(name, ep, eyes, alarms, ctx.clock);
  }
  if (!s.ok()) {
    error = s.error();
    return {};
  }
  if (!ctx.clock) {
    error = "no clock to time its samples";
    return {};
  }
  return {nullptr, std::move(dev)};
}

}  // namespace

void registerModbusBackend(Registry& registry) {
  registry.add("modbus", {Role::kE1, Role::kE2, Role::kManipulator, Role::kIo}, makeModbus);
}

}  // namespace billetmark::hal

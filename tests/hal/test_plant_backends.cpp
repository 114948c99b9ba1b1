// The plant's backends against devices that speak their protocols on this machine: a Modbus TCP
// server in this process (libmodbus) for `modbus`, and Aravis' fake GigE camera for `aravis`.
// Each is made from a site file through the registry, as `run --site` makes them.
#include <gtest/gtest.h>
#include <modbus/modbus.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <chrono>
#include <cmath>
#include <cstring>
#include <cerrno>
#include <mutex>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <tuple>
#include <utility>

#include "hal/plant_backends.hpp"
#include "hal/session.hpp"
#include "hal/sim_line.hpp"
#include "scenarios/scenario.hpp"
#include "scenarios/site_file.hpp"
#include "trial.hpp"

using namespace billetmark;
using hal::Role;
using hal::Status;

namespace {

/// A Modbus TCP server on 127.0.0.1 (a free port) serving one mapping: 16 coils, 16 discrete
/// inputs, 16 holding and 16 input registers. `silent` accepts connections and never answers.
class ModbusServer {
 public:
  explicit ModbusServer(bool silent = false) : silent_(silent) {
    ctx_ = modbus_new_tcp("127.0.0.1", 0);
    map_ = modbus_mapping_new(16, 16, 16, 16);
    listen_ = modbus_tcp_listen(ctx_, 1);
    sockaddr_in a{};
    socklen_t n = sizeof a;
    getsockname(listen_, reinterpret_cast<sockaddr*>(&a), &n);
    port_ = ntohs(a.sin_port);
    thread_ = std::thread([this] { serve(); });
  }
  ~ModbusServer() {
    stop_ = true;
    shutdown(listen_, SHUT_RDWR);
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (client_ >= 0) shutdown(client_, SHUT_RDWR);
    }
    thread_.join();
    ::close(listen_);
    modbus_mapping_free(map_);
    modbus_free(ctx_);
  }
  int port() const { return port_; }
  void setInputRegisters(int at, std::uint16_t a, std::uint16_t b) {
    std::lock_guard<std::mutex> lock(mu_);
    map_->tab_input_registers[at] = a;
    map_->tab_input_registers[at + 1] = b;
  }
  void setHoldingRegisters(int at, std::uint16_t a, std::uint16_t b) {
    std::lock_guard<std::mutex> lock(mu_);
    map_->tab_registers[at] = a;
    map_->tab_registers[at + 1] = b;
  }
  void setDiscreteInput(int at, bool on) {
    std::lock_guard<std::mutex> lock(mu_);
    map_->tab_input_bits[at] = on ? 1 : 0;
  }
  bool coil(int at) {
    std::lock_guard<std::mutex> lock(mu_);
    return map_->tab_bits[at] != 0;
  }
  /// Runs `f(mapping)` with the server's mapping held (no request is served meanwhile).
  template <class F>
  void withMap(F&& f) {
    std::lock_guard<std::mutex> lock(mu_);
    f(*map_);
  }
  /// Drops the client's connection (a cable pulled and put back).
  void dropClient() {
    std::lock_guard<std::mutex> lock(mu_);
    if (client_ >= 0) shutdown(client_, SHUT_RDWR);
  }

 private:
  void serve() {
    std::uint8_t query[MODBUS_TCP_MAX_ADU_LENGTH];
    while (!stop_) {
      int listening = listen_;
      const int s = modbus_tcp_accept(ctx_, &listening);  // the connection's socket
      if (s == -1) break;
      {
        std::lock_guard<std::mutex> lock(mu_);
        client_ = s;
      }
      while (!stop_) {
        const int rc = modbus_receive(ctx_, query);
        if (rc == -1) break;
        if (rc == 0 || silent_) continue;
        std::lock_guard<std::mutex> lock(mu_);
        modbus_reply(ctx_, query, rc, map_);
      }
      std::lock_guard<std::mutex> lock(mu_);
      ::close(client_);
      client_ = -1;
    }
  }

  bool silent_;
  modbus_t* ctx_ = nullptr;
  modbus_mapping_t* map_ = nullptr;
  int listen_ = -1, client_ = -1, port_ = 0;
  std::atomic<bool> stop_{false};
  std::mutex mu_;
  std::thread thread_;
};

/// The twin's line for the devices a site leaves as `sim`.
struct PlantBackends : ::testing::Test {
  hal::SimLine line{hal::SimLineConfig{}, 7};
  hal::AssembledDevices d;

  std::string assemble(const std::string& yaml) {
    const hal::SiteConfig site = scenarios::parseSiteFile(yaml, "plant.yaml");
    return hal::builtinRegistry().assemble(site, &line, d);
  }
};

std::string encoderSite(int port, const std::string& extra = "") {
  return "clock: sim\ndevices:\n  e1: {backend: modbus, address: 127.0.0.1, port: " + std::to_string(port) +
         ", register: 2, counts_per_mm: 4.0, timeout_ms: 200" + extra + "}\n";
}

}  // namespace

TEST_F(PlantBackends, TheRegistryOffersThemForTheirDevices) {
  const hal::Registry reg = hal::builtinRegistry();
  EXPECT_EQ(reg.backends(Role::kE1), (std::vector<std::string>{"modbus", "sim"}));
  EXPECT_EQ(reg.backends(Role::kIo), (std::vector<std::string>{"modbus", "sim"}));
  EXPECT_EQ(reg.backends(Role::kManipulator), (std::vector<std::string>{"modbus", "sim"}));
  EXPECT_EQ(reg.backends(Role::kCameraA), (std::vector<std::string>{"aravis", "sim"}));
  EXPECT_EQ(reg.backends(Role::kCamera3D), (std::vector<std::string>{"aravis", "sim"}));
}

TEST_F(PlantBackends, ModbusEncoderReadsTheCountAcrossTheCountersWrap) {
  ModbusServer server;
  server.setInputRegisters(2, 0xFFFF, 0xFFF0);  // high word first: 2^32 - 16
  ASSERT_EQ(assemble(encoderSite(server.port())), "");
  ASSERT_NE(d.e1, nullptr);
  EXPECT_EQ(d.e2, &line.e2()) << "the other devices stay the twin's";
  EXPECT_DOUBLE_EQ(d.e1->countsPerMm(), 4.0);
  EXPECT_EQ(d.e1->read().status, Status::kNotOpen);
  ASSERT_EQ(d.e1->open(), Status::kOk) << d.e1->lastError();
  EXPECT_EQ(d.e1->read().status, Status::kNotStarted);
  ASSERT_EQ(d.e1->start(), Status::kOk);
  line.clock().waitUntil(0.05);  // the line's clock, not the device's, times the sample
  auto a = d.e1->read();
  ASSERT_TRUE(a.ok()) << a.message;
  EXPECT_EQ(a.value->count, 4294967280LL);
  EXPECT_GE(a.value->timestamp_s, 0.05);
  EXPECT_DOUBLE_EQ(a.value->timestamp_s, line.clock().nowS());
  server.setInputRegisters(2, 0x0000, 0x0010);  // 32 counts on, through the 32-bit wrap
  auto b = d.e1->read();
  ASSERT_TRUE(b.ok()) << b.message;
  EXPECT_EQ(b.value->count, 4294967312LL);
  EXPECT_EQ(d.e1->close(), Status::kOk);
}

// The latch of a station's photo-eye (latch_register): the count at the edge, its direction,
// and a sequence that steps with every new edge number, the count taken the short way round
// from the last one read.
TEST_F(PlantBackends, ModbusEncoderReadsTheCountLatchedAtThePhotoEyesEdge) {
  ModbusServer server;
  server.setInputRegisters(2, 0xFFFF, 0xFFF0);  // the count now: 2^32 - 16
  server.setInputRegisters(6, 0x0000, 0x0000);  // no edge latched yet
  server.setInputRegisters(8, 0x0000, 0x0000);
  ASSERT_EQ(assemble(encoderSite(server.port(), ", latch_register: 6")), "");
  ASSERT_EQ(d.e1->latch().status, Status::kNotOpen);
  ASSERT_EQ(d.e1->open(), Status::kOk) << d.e1->lastError();
  ASSERT_EQ(d.e1->start(), Status::kOk);
  ASSERT_TRUE(d.e1->read().ok());
  auto none = d.e1->latch();
  ASSERT_TRUE(none.ok()) << none.message;
  EXPECT_EQ(none.value->sequence, 0u) << "edge number 0: nothing latched yet";

  // A billet came (bit 15) at count 2^32 - 32, edge number 1.
  server.setInputRegisters(6, 0xFFFF, 0xFFE0);
  server.setInputRegisters(8, 0x8001, 0x0000);
  auto up = d.e1->latch();
  ASSERT_TRUE(up.ok()) << up.message;
  EXPECT_EQ(up.value->count, 4294967264LL);
  EXPECT_TRUE(up.value->rising);
  EXPECT_EQ(up.value->sequence, 1u);
  auto again = d.e1->latch();
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again.value->sequence, 1u) << "the same edge read twice is one edge";

  // Through the counter's wrap: the count read is 2^32 + 16, the tail latched at 2^32 - 6, on
  // the other side of the wrap.
  server.setInputRegisters(2, 0x0000, 0x0010);
  auto now = d.e1->read();
  ASSERT_TRUE(now.ok());
  ASSERT_EQ(now.value->count, 4294967312LL);
  server.setInputRegisters(6, 0xFFFF, 0xFFFA);
  server.setInputRegisters(8, 0x0002, 0x0000);
  auto down = d.e1->latch();
  ASSERT_TRUE(down.ok()) << down.message;
  EXPECT_EQ(down.value->count, 4294967290LL);
  EXPECT_FALSE(down.value->rising);
  EXPECT_EQ(down.value->sequence, 2u);

  // The edge numbers go round (32767, then 1); a module that starts again holds no edge (0).
  server.setInputRegisters(8, 0xFFFF, 0x0000);
  ASSERT_TRUE(d.e1->latch().ok());
  server.setInputRegisters(8, 0x8001, 0x0000);
  auto round = d.e1->latch();
  ASSERT_TRUE(round.ok());
  EXPECT_EQ(round.value->sequence, 4u);
  EXPECT_TRUE(round.value->rising);
  server.setInputRegisters(8, 0x0000, 0x0000);
  auto reset = d.e1->latch();
  ASSERT_TRUE(reset.ok());
  EXPECT_EQ(reset.value->sequence, 0u);

  ASSERT_EQ(assemble(encoderSite(server.port())), "");
  ASSERT_EQ(d.e1->open(), Status::kOk);
  ASSERT_EQ(d.e1->start(), Status::kOk);
  EXPECT_EQ(d.e1->latch().status, Status::kUnsupported) << "no latch_register: the device latches nothing";
}

TEST_F(PlantBackends, ModbusEncoderHoldingRegistersLowWordFirst) {
  ModbusServer server;
  server.setHoldingRegisters(2, 0x5678, 0x1234);
  ASSERT_EQ(assemble(encoderSite(server.port(), ", register_type: holding, word_order: low_first")), "");
  ASSERT_EQ(d.e1->open(), Status::kOk) << d.e1->lastError();
  ASSERT_EQ(d.e1->start(), Status::kOk);
  auto r = d.e1->read();
  ASSERT_TRUE(r.ok()) << r.message;
  EXPECT_EQ(r.value->count, 0x12345678LL);
}

TEST_F(PlantBackends, ModbusEncoderConnectsAgainAfterTheLinkDrops) {
  ModbusServer server;
  server.setInputRegisters(2, 0, 100);
  ASSERT_EQ(assemble(encoderSite(server.port())), "");
  ASSERT_EQ(d.e1->open(), Status::kOk);
  ASSERT_EQ(d.e1->start(), Status::kOk);
  ASSERT_TRUE(d.e1->read().ok());
  server.dropClient();
  // The read on the dropped link fails as a device error (or already connects again).
  auto r = d.e1->read();
  if (!r.ok()) {
    EXPECT_EQ(r.status, Status::kDeviceError) << r.message;
    EXPECT_NE(r.message.find("127.0.0.1"), std::string::npos) << r.message;
    r = d.e1->read();
  }
  ASSERT_TRUE(r.ok()) << r.message;
  EXPECT_EQ(r.value->count, 100);
}

TEST_F(PlantBackends, ModbusDeviceThatDoesNotAnswerTimesOut) {
  ModbusServer server(/*silent=*/true);
  ASSERT_EQ(assemble(encoderSite(server.port())), "");
  ASSERT_EQ(d.e1->open(), Status::kOk) << d.e1->lastError();
  ASSERT_EQ(d.e1->start(), Status::kOk);
  const auto r = d.e1->read();
  EXPECT_EQ(r.status, Status::kTimeout) << r.message;
  EXPECT_NE(r.message.find("reading registers 2-3 at 127.0.0.1"), std::string::npos) << r.message;
}

TEST_F(PlantBackends, ModbusDeviceNobodyListensForIsADeviceError) {
  int port = 0;
  {
    ModbusServer gone;  // a port that was free a moment ago, now closed
    port = gone.port();
  }
  ASSERT_EQ(assemble(encoderSite(port)), "");
  EXPECT_EQ(d.e1->open(), Status::kDeviceError);
  EXPECT_NE(d.e1->lastError().find("cannot connect to 127.0.0.1:" + std::to_string(port)), std::string::npos)
      << d.e1->lastError();
}

TEST_F(PlantBackends, ModbusIoReadsPhotoEyesAndSetsAlarms) {
  ModbusServer server;
  server.setDiscreteInput(3, true);
  ASSERT_EQ(assemble("clock: sim\ndevices:\n  io: {backend: modbus, address: 127.0.0.1, port: " +
                     std::to_string(server.port()) + ", eye_detection: 3, eye_chalk: 4, alarm_camera3d_timeout: 7}\n"),
            "");
  ASSERT_EQ(d.io->open(), Status::kOk) << d.io->lastError();
  ASSERT_EQ(d.io->start(), Status::kOk);
  auto det = d.io->photoEye("detection");
  ASSERT_TRUE(det.ok()) << det.message;
  EXPECT_TRUE(*det.value);
  auto chalk = d.io->photoEye("chalk");
  ASSERT_TRUE(chalk.ok()) << chalk.message;
  EXPECT_FALSE(*chalk.value);
  const auto none = d.io->photoEye("camera3d");
  EXPECT_EQ(none.status, Status::kInvalidArgument);
  EXPECT_NE(none.message.find("set eye_camera3d"), std::string::npos) << none.message;
  EXPECT_EQ(d.io->setAlarm("camera3d_timeout", true), Status::kOk);
  EXPECT_TRUE(server.coil(7));
  EXPECT_EQ(d.io->setAlarm("camera3d_timeout", false), Status::kOk);
  EXPECT_FALSE(server.coil(7));
  EXPECT_EQ(d.io->setAlarm("no_such_alarm", true), Status::kInvalidArgument);
  EXPECT_NE(d.io->lastError().find("set alarm_no_such_alarm"), std::string::npos) << d.io->lastError();
}

namespace {

float floatAt(const std::uint16_t* r) {  // high word first
  const std::uint32_t u = (static_cast<std::uint32_t>(r[0]) << 16) | r[1];
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}

/// A robot cell's controller on the register map of hal/plant_backends.hpp: it takes each new
/// command (sequence number changed) after `take_ms`, moves for `move_ms`, and faults with code 7
/// on a move beyond x = 2 m.
class CellEmulator {
 public:
  CellEmulator(ModbusServer& server, int take_ms, int move_ms)
      : server_(server), take_ms_(take_ms), move_ms_(move_ms), thread_([this] { loop(); }) {}
  ~CellEmulator() {
    stop_ = true;
    thread_.join();
  }
  int moves() const { return moves_; }
  float lastX() const { return last_x_; }

 private:
  void loop() {
    std::uint16_t seen = 0;
    while (!stop_) {
      std::uint16_t cmd = 0, seq = 0;
      float x = 0;
      server_.withMap([&](modbus_mapping_t& m) {
        cmd = m.tab_registers[8];
        seq = m.tab_registers[9];
        x = floatAt(m.tab_registers);
      });
      if (seq != seen) {
        seen = seq;
        std::this_thread::sleep_for(std::chrono::milliseconds(take_ms_));
        const bool fault = cmd == 1 && x > 2000.0f;
        server_.withMap([&](modbus_mapping_t& m) {
          m.tab_input_registers[0] = fault ? 2 : (cmd == 1 ? 1 : 0);
          m.tab_input_registers[1] = seq;
          m.tab_input_registers[2] = fault ? 7 : 0;
        });
        if (cmd == 1 && !fault) {
          ++moves_;
          last_x_ = x;
          std::this_thread::sleep_for(std::chrono::milliseconds(move_ms_));
          server_.withMap([&](modbus_mapping_t& m) { m.tab_input_registers[0] = 0; });
        }
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
  }
  ModbusServer& server_;
  int take_ms_, move_ms_;
  std::atomic<bool> stop_{false};
  std::atomic<int> moves_{0};
  std::atomic<float> last_x_{0.0f};
  std::thread thread_;
};

/// Polls the manipulator's state until it is not `s` (at most about 20 s).
hal::Result<hal::ManipulatorState> waitWhile(hal::Manipulator& m, hal::ManipulatorState s) {
  auto r = m.state();
  for (int i = 0; i < 20000 && r.ok() && *r.value == s; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
    r = m.state();
  }
  return r;
}

}  // namespace

TEST_F(PlantBackends, ModbusManipulatorCommandsTheCellThroughItsRegisterMap) {
  ModbusServer server;
  // Slow to take a command, so that the test sees it pending even on a loaded machine.
  CellEmulator cell(server, /*take_ms=*/200, /*move_ms=*/100);
  ASSERT_EQ(assemble("clock: sim\ndevices:\n  manipulator: {backend: modbus, address: 127.0.0.1, port: " +
                     std::to_string(server.port()) + "}\n"),
            "");
  hal::Manipulator& arm = *d.manipulator;
  ASSERT_EQ(arm.open(), Status::kOk) << arm.lastError();
  ASSERT_EQ(arm.start(), Status::kOk);
  auto st = arm.state();
  ASSERT_TRUE(st.ok()) << st.message;
  EXPECT_EQ(*st.value, hal::ManipulatorState::kIdle);

  ASSERT_EQ(arm.moveTo(Eigen::Vector3d(1.25, -0.5, 0.3), 0.8), Status::kOk) << arm.lastError();
  server.withMap([&](modbus_mapping_t& m) {
    EXPECT_FLOAT_EQ(floatAt(m.tab_registers + 0), 1250.0f);
    EXPECT_FLOAT_EQ(floatAt(m.tab_registers + 2), -500.0f);
    EXPECT_FLOAT_EQ(floatAt(m.tab_registers + 4), 300.0f);
    EXPECT_FLOAT_EQ(floatAt(m.tab_registers + 6), 800.0f);
    EXPECT_EQ(m.tab_registers[8], 1);
    EXPECT_EQ(m.tab_registers[9], 1);
  });
  EXPECT_EQ(arm.state().value, hal::ManipulatorState::kMoving) << "a command not yet taken reads as moving";
  EXPECT_EQ(arm.penDown(), Status::kBusy) << "the cell has not taken the move yet";
  st = waitWhile(arm, hal::ManipulatorState::kMoving);
  ASSERT_TRUE(st.ok()) << st.message;
  EXPECT_EQ(*st.value, hal::ManipulatorState::kIdle);
  EXPECT_EQ(cell.moves(), 1);
  EXPECT_FLOAT_EQ(cell.lastX(), 1250.0f);

  ASSERT_EQ(arm.penDown(), Status::kOk) << arm.lastError();
  server.withMap([&](modbus_mapping_t& m) {
    EXPECT_EQ(m.tab_registers[8], 2);
    EXPECT_EQ(m.tab_registers[9], 2);
    EXPECT_FLOAT_EQ(floatAt(m.tab_registers + 0), 1250.0f) << "a pen command leaves the target alone";
  });
  EXPECT_EQ(arm.stopMotion(), Status::kOk) << "a stop goes even before the last command is taken";
  st = waitWhile(arm, hal::ManipulatorState::kMoving);
  ASSERT_TRUE(st.ok()) << st.message;
  EXPECT_EQ(*st.value, hal::ManipulatorState::kIdle);
  server.withMap([&](modbus_mapping_t& m) {
    EXPECT_EQ(m.tab_registers[8], 4);
    EXPECT_EQ(m.tab_input_registers[1], 3) << "the cell took the stop";
  });

  // A move the cell refuses: a fault, with its code.
  ASSERT_EQ(arm.moveTo(Eigen::Vector3d(2.5, 0, 0), 0.8), Status::kOk);
  st = waitWhile(arm, hal::ManipulatorState::kMoving);
  ASSERT_EQ(st.status, Status::kOk);
  EXPECT_EQ(*st.value, hal::ManipulatorState::kFault);
  EXPECT_NE(st.message.find("fault code 7"), std::string::npos) << st.message;

  EXPECT_EQ(arm.moveTo(Eigen::Vector3d(std::nan(""), 0, 0), 0.8), Status::kInvalidArgument);
  EXPECT_EQ(arm.moveTo(Eigen::Vector3d(1, 0, 0), 0.0), Status::kInvalidArgument);
  EXPECT_NE(arm.lastError().find("finite target and a speed > 0"), std::string::npos) << arm.lastError();
}

TEST_F(PlantBackends, ModbusManipulatorReadsTheChalkHoldersTravelWhenTheCellHasTheSensor) {
  ModbusServer server;
  const std::string at = "{backend: modbus, address: 127.0.0.1, port: " + std::to_string(server.port());
  {
    ASSERT_EQ(assemble("clock: sim\ndevices:\n  manipulator: " + at + "}\n"), "");
    hal::Manipulator& arm = *d.manipulator;
    ASSERT_EQ(arm.open(), Status::kOk) << arm.lastError();
    ASSERT_EQ(arm.start(), Status::kOk);
    const auto c = arm.chalk();
    EXPECT_EQ(c.status, Status::kUnsupported) << "no chalk_register: the cell has no travel sensor";
    EXPECT_NE(c.message.find("no chalk holder travel sensor"), std::string::npos) << c.message;
    arm.stop();
    arm.close();
  }
  d = {};
  ASSERT_EQ(assemble("clock: sim\ndevices:\n  manipulator: " + at + ", chalk_register: 10}\n"), "");
  hal::Manipulator& arm = *d.manipulator;
  ASSERT_EQ(arm.open(), Status::kOk) << arm.lastError();
  ASSERT_EQ(arm.start(), Status::kOk);
  server.setInputRegisters(10, 412, 0);
  auto c = arm.chalk();
  ASSERT_TRUE(c.ok()) << c.message;
  EXPECT_NEAR(c.value->compression_m, 4.12e-3, 1e-12);
  EXPECT_FALSE(c.value->bottomed_out);
  server.setInputRegisters(10, 1500, 1);
  c = arm.chalk();
  ASSERT_TRUE(c.ok()) << c.message;
  EXPECT_NEAR(c.value->compression_m, 15e-3, 1e-12);
  EXPECT_TRUE(c.value->bottomed_out);
  server.setInputRegisters(10, 0, 3);
  c = arm.chalk();
  EXPECT_EQ(c.status, Status::kDeviceError);
  EXPECT_NE(c.message.find("bottomed-out register holds 3"), std::string::npos) << c.message;
}

namespace {
/// `billetmark devices --site` on `site_text`, as a commissioning engineer runs it: its exit code
/// and what it printed.
std::pair<int, std::string> devicesCheck(const std::string& site_text) {
  const std::string dir =
      (std::filesystem::path(testing::TempDir()) / ("billetmark_devices_" + std::to_string(::getpid()))).string();
  std::filesystem::create_directories(dir);
  const std::string site = dir + "/site.yaml";
  {
    std::FILE* f = std::fopen(site.c_str(), "w");
    if (!f) return {-1, "cannot write " + site};
    std::fputs(site_text.c_str(), f);
    std::fclose(f);
  }
  const std::string cmd = std::string(BILLETMARK_CLI) + " devices --site " + site + " --timeout-s 1 2>&1";
  std::FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return {-1, "cannot run " + cmd};
  std::string out;
  char buf[512];
  while (std::fgets(buf, sizeof buf, p)) out += buf;
  const int status = ::pclose(p);
  std::filesystem::remove_all(dir);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}
}  // namespace

// The check a commissioning engineer runs before the first shift shows the chalk holder's
// reading, says when there is no sensor, and fails on a sensor that answers nonsense.
TEST_F(PlantBackends, TheDevicesCheckShowsTheChalkHoldersReading) {
  ModbusServer server;
  const std::string site = "site: cell\nclock: sim\ndevices:\n  manipulator: {backend: modbus, address: 127.0.0.1, port: " +
                           std::to_string(server.port());
  server.setInputRegisters(10, 412, 0);
  auto [code, out] = devicesCheck(site + ", chalk_register: 10}\n");
  EXPECT_EQ(code, 0) << out;
  EXPECT_NE(out.find("manipulator modbus  ok"), std::string::npos) << out;
  EXPECT_NE(out.find("chalk holder 4.12 mm in"), std::string::npos) << out;
  EXPECT_NE(out.find("1 plant device(s) probed, 0 failed"), std::string::npos) << out;

  server.setInputRegisters(10, 1500, 1);
  std::tie(code, out) = devicesCheck(site + ", chalk_register: 10}\n");
  EXPECT_EQ(code, 0) << out;
  EXPECT_NE(out.find("chalk holder 15.00 mm in (bottomed out)"), std::string::npos) << out;

  std::tie(code, out) = devicesCheck(site + "}\n");
  EXPECT_EQ(code, 0) << out;
  EXPECT_NE(out.find("chalk holder: no sensor (strokes are not checked)"), std::string::npos) << out;

  server.setInputRegisters(10, 0, 7);
  std::tie(code, out) = devicesCheck(site + ", chalk_register: 10}\n");
  EXPECT_EQ(code, 5) << out;
  EXPECT_NE(out.find("FAILED"), std::string::npos) << out;
  EXPECT_NE(out.find("bottomed-out register holds 7"), std::string::npos) << out;
}

// `billetmark devices` reads each encoder's latch too: the last edge, none yet, or no latch.
TEST_F(PlantBackends, TheDevicesCheckShowsTheEncodersLatch) {
  ModbusServer server;
  server.setInputRegisters(0, 0x0000, 0x0400);  // the count: 1024
  server.setInputRegisters(2, 0x0000, 0x03F0);  // a billet came at 1008, edge number 5
  server.setInputRegisters(4, 0x8005, 0x0000);
  const std::string site = "clock: steady\ndevices:\n  e1: {backend: modbus, address: 127.0.0.1, port: " +
                           std::to_string(server.port()) + ", register: 0, counts_per_mm: 4.0";
  auto [code, out] = devicesCheck(site + ", latch_register: 2}\n");
  EXPECT_EQ(code, 0) << out;
  EXPECT_NE(out.find("count 1024 (4.000000 counts/mm), latch: last edge rising at count 1008"), std::string::npos) << out;

  server.setInputRegisters(4, 0x0000, 0x0000);
  std::tie(code, out) = devicesCheck(site + ", latch_register: 2}\n");
  EXPECT_EQ(code, 0) << out;
  EXPECT_NE(out.find("latch: no edge yet"), std::string::npos) << out;

  std::tie(code, out) = devicesCheck(site + "}\n");
  EXPECT_EQ(code, 0) << out;
  EXPECT_NE(out.find("latch: none (edges at the count read)"), std::string::npos) << out;

  std::tie(code, out) = devicesCheck(site + ", latch_register: 14}\n");  // past the server's 16 registers
  EXPECT_EQ(code, 5) << out;
  EXPECT_NE(out.find("latch: "), std::string::npos) << out;
  EXPECT_NE(out.find("reading latch registers 14-16"), std::string::npos) << out;
}

TEST_F(PlantBackends, BadSettingsAreRefusedByName) {
  auto err = [&](const std::string& dev) { return assemble("clock: sim\ndevices:\n  " + dev + "\n"); };
  EXPECT_NE(err("e1: {backend: modbus, register: 0, counts_per_mm: 4}").find("devices.e1 (modbus): address: missing"),
            std::string::npos);
  EXPECT_NE(err("e1: {backend: modbus, address: plc, register: 0}").find("counts_per_mm: missing"), std::string::npos);
  EXPECT_NE(err("e1: {backend: modbus, address: plc, register: 0, counts_per_mm: -4}").find("counts_per_mm: -4 is out of range"),
            std::string::npos);
  EXPECT_NE(err("e1: {backend: modbus, address: plc, register: 0, counts_per_mm: 4, word_order: big}").find("word_order: 'big'"),
            std::string::npos);
  EXPECT_NE(err("e1: {backend: modbus, address: plc, register: 0, counts_per_mm: 4, latch_register: 65534}")
                .find("latch_register: 65534 is out of range"),
            std::string::npos);
  EXPECT_NE(err("e1: {backend: modbus, address: plc, register: 4, counts_per_mm: 4, latch_register: 2}")
                .find("latch_register: 2-4 overlaps the count's registers 4-5"),
            std::string::npos);
  EXPECT_NE(err("e1: {backend: modbus, address: plc, register: 0, counts_per_mm: 4, timout_ms: 5}")
                .find("unknown setting 'timout_ms' for the modbus backend"),
            std::string::npos);
  EXPECT_NE(err("e1: {backend: modbus, address: plc, port: http, register: 0, counts_per_mm: 4}").find("port: 'http' is not a number"),
            std::string::npos);
  EXPECT_NE(err("io: {backend: modbus, address: plc, eye_exit: 2}").find("no station 'exit'"), std::string::npos);
  EXPECT_NE(err("manipulator: {backend: modbus, address: plc, command_register: 65530}")
                .find("command_register: 65530 is out of range"),
            std::string::npos);
  EXPECT_NE(err("camera_a: {backend: aravis}").find("devices.camera_a (aravis): id: missing"), std::string::npos);
  EXPECT_NE(err("camera_b: {backend: aravis, id: Fake_1, pixel_format: RGB8}").find("pixel_format: 'RGB8'"),
            std::string::npos);
  EXPECT_NE(err("camera3d: {backend: aravis, id: Fake_1, depth_format: Z16}").find("depth_format: 'Z16' is not Coord3D_C16 or Mono16"),
            std::string::npos);
  EXPECT_NE(err("camera3d: {backend: aravis, id: Fake_1, depth_scale_mm: 0}").find("depth_scale_mm: 0 is out of range"),
            std::string::npos);
  EXPECT_NE(err("camera3d: {backend: aravis, id: Fake_1, intensity: stereo}").find("intensity: 'stereo'"),
            std::string::npos);
  EXPECT_NE(err("camera3d: {backend: aravis, id: Fake_1, every_mm: 100}").find("unknown setting 'every_mm'"),
            std::string::npos);
  EXPECT_NE(err("camera3d: {backend: aravis, id: Fake_1, exposure_delay_ms: -5}").find("exposure_delay_ms: -5 is out of range"),
            std::string::npos);
  EXPECT_NE(err("e1: {backend: aravis, id: Fake_1}").find("no backend 'aravis' for it"), std::string::npos);
}

TEST_F(PlantBackends, AravisCameraGrabsFramesFromAGigECamera) {
  hal::enableAravisFakeCamera();
  ASSERT_EQ(assemble("clock: sim\ndevices:\n  camera_a: {backend: aravis, id: Fake_1, every_mm: 100}\n"
                     "  camera_b: {backend: aravis, id: Fake_1, pixel_format: Mono16}\n"),
            "");
  hal::Camera2D& cam = *d.camera_a;
  EXPECT_EQ(cam.grab(0.1).status, Status::kNotOpen);
  ASSERT_EQ(cam.open(), Status::kOk) << cam.lastError();
  hal::Trigger2D every;
  every.every_mm = 50.0;
  EXPECT_EQ(cam.setTrigger(every), Status::kInvalidArgument) << "wired for 100 mm";
  EXPECT_NE(cam.lastError().find("wired for every 100"), std::string::npos) << cam.lastError();
  hal::Trigger2D soft;
  soft.mode = hal::Trigger2D::Mode::kSoftware;
  ASSERT_EQ(cam.setTrigger(soft), Status::kOk) << cam.lastError();
  EXPECT_EQ(cam.grab(0.1).status, Status::kNotStarted);
  ASSERT_EQ(cam.start(), Status::kOk) << cam.lastError();
  std::uint64_t last_id = 0;
  for (int i = 0; i < 3; ++i) {
    ASSERT_EQ(cam.softwareTrigger(), Status::kOk) << cam.lastError();
    const auto f = cam.grab(5.0);
    ASSERT_TRUE(f.ok()) << f.message;
    EXPECT_EQ(f.value->image.cols, 512);
    EXPECT_EQ(f.value->image.rows, 512);
    EXPECT_EQ(f.value->image.type(), CV_8UC1);
    EXPECT_FALSE(f.value->encoder_count.has_value()) << "no encoder chunk configured";
    if (i > 0) EXPECT_GT(f.value->frame_id, last_id);
    last_id = f.value->frame_id;
  }
  EXPECT_EQ(cam.stop(), Status::kOk);
  EXPECT_EQ(cam.close(), Status::kOk);

  hal::Camera2D& cam16 = *d.camera_b;
  ASSERT_EQ(cam16.open(), Status::kOk) << cam16.lastError();
  ASSERT_EQ(cam16.start(), Status::kOk) << cam16.lastError();
  const auto f16 = cam16.grab(5.0);
  ASSERT_TRUE(f16.ok()) << f16.message;
  EXPECT_EQ(f16.value->image.type(), CV_16UC1);
  EXPECT_EQ(cam16.close(), Status::kOk);
}

TEST_F(PlantBackends, AravisCameraThatIsNotThereSaysWhichThereAre) {
  hal::enableAravisFakeCamera();
  ASSERT_EQ(assemble("clock: sim\ndevices:\n  camera_a: {backend: aravis, id: Basler-0000}\n"), "");
  EXPECT_EQ(d.camera_a->open(), Status::kDeviceError);
  EXPECT_NE(d.camera_a->lastError().find("no camera 'Basler-0000'"), std::string::npos) << d.camera_a->lastError();
  EXPECT_NE(d.camera_a->lastError().find("cameras found: Fake_1"), std::string::npos) << d.camera_a->lastError();
}

TEST_F(PlantBackends, AravisCameraWithAnEncoderChunkItDoesNotHaveIsRefusedAtOpen) {
  hal::enableAravisFakeCamera();
  ASSERT_EQ(assemble("clock: sim\ndevices:\n  camera_a: {backend: aravis, id: Fake_1, encoder_chunk: EncoderValue}\n"), "");
  EXPECT_EQ(d.camera_a->open(), Status::kDeviceError);
  EXPECT_NE(d.camera_a->lastError().find("EncoderValue"), std::string::npos) << d.camera_a->lastError();
}

// The 3D camera: a range frame per software trigger, with the depth scale and intrinsics the
// site gives (Aravis' fake camera has no Scan3d features, so its Mono16 stands in for a range).
TEST_F(PlantBackends, AravisDepthCameraAcquiresOneRangeFramePerTrigger) {
  hal::enableAravisFakeCamera();
  ASSERT_EQ(assemble("clock: sim\ndevices:\n  camera3d: {backend: aravis, id: Fake_1, depth_format: Mono16, "
                     "depth_scale_mm: 0.05, fx_px: 1200, cx_px: 256, cy_px: 250}\n"),
            "");
  hal::Camera3D& cam = *d.camera3d;
  EXPECT_EQ(cam.trigger(), Status::kNotOpen);
  ASSERT_EQ(cam.open(), Status::kOk) << cam.lastError();
  EXPECT_EQ(cam.trigger(), Status::kNotStarted);
  ASSERT_EQ(cam.start(), Status::kOk) << cam.lastError();
  EXPECT_EQ(cam.fetch(0.1).status, Status::kInvalidArgument) << "nothing triggered";
  for (int i = 0; i < 2; ++i) {
    ASSERT_EQ(cam.trigger(), Status::kOk) << cam.lastError();
    EXPECT_EQ(cam.trigger(), Status::kBusy) << "one acquisition at a time";
    const auto f = cam.fetch(5.0);
    ASSERT_TRUE(f.ok()) << f.message;
    EXPECT_EQ(f.value->width, 512);
    EXPECT_EQ(f.value->height, 512);
    ASSERT_EQ(f.value->depth.size(), 512u * 512u);
    EXPECT_DOUBLE_EQ(f.value->depth_scale_m, 0.05e-3);
    EXPECT_DOUBLE_EQ(f.value->intrinsics.fx_px, 1200.0);
    EXPECT_DOUBLE_EQ(f.value->intrinsics.fy_px, 1200.0) << "fy_px defaults to fx_px";
    EXPECT_DOUBLE_EQ(f.value->intrinsics.cx_px, 256.0);
    EXPECT_DOUBLE_EQ(f.value->intrinsics.cy_px, 250.0);
    EXPECT_TRUE(f.value->intensity.empty()) << "intensity: none";
    std::size_t nonzero = 0;
    for (std::uint16_t v : f.value->depth) nonzero += v != 0;
    EXPECT_GT(nonzero, 0u) << "the frame's data were copied";
  }
  EXPECT_EQ(cam.fetch(0.1).status, Status::kInvalidArgument) << "fetched already";
  EXPECT_EQ(cam.stop(), Status::kOk);
  EXPECT_EQ(cam.close(), Status::kOk);
}

// A structured-light camera shows the line some time after its software trigger. The site
// gives that delay, and the frame's timestamp is the trigger's time plus it: the controller
// places the flaw's start by the billet's travel to then.
TEST_F(PlantBackends, AravisDepthCameraStampsItsFrameWithTheExposureDelayTheSiteGives) {
  hal::enableAravisFakeCamera();
  for (const double delay_ms : {0.0, 40.0}) {
    SCOPED_TRACE("exposure_delay_ms " + std::to_string(delay_ms));
    d = {};
    ASSERT_EQ(assemble("clock: sim\ndevices:\n  camera3d: {backend: aravis, id: Fake_1, depth_format: Mono16, "
                       "depth_scale_mm: 0.05, fx_px: 1200, cx_px: 256, cy_px: 250" +
                       (delay_ms > 0 ? ", exposure_delay_ms: 40" : std::string()) + "}\n"),
              "");
    hal::Camera3D& cam = *d.camera3d;
    ASSERT_EQ(cam.open(), Status::kOk) << cam.lastError();
    ASSERT_EQ(cam.start(), Status::kOk) << cam.lastError();
    line.clock().waitUntil(line.clock().nowS() + 0.25);
    const double t_trigger = line.clock().nowS();
    ASSERT_EQ(cam.trigger(), Status::kOk) << cam.lastError();
    const auto f = cam.fetch(5.0);
    ASSERT_TRUE(f.ok()) << f.message;
    EXPECT_DOUBLE_EQ(f.value->timestamp_s, t_trigger + delay_ms * 1e-3);
    EXPECT_EQ(cam.close(), Status::kOk);
  }
}

TEST_F(PlantBackends, AravisDepthCameraWithoutWhatItNeedsIsRefusedAtOpen) {
  hal::enableAravisFakeCamera();
  const struct { const char* settings; const char* why; } cases[] = {
      // No depth scale given, and the camera has no Scan3dCoordinateScale to read it from.
      {"depth_format: Mono16", "set depth_scale_mm: the camera has no Scan3dCoordinateScale"},
      // The scale given, the focal length neither given nor readable.
      {"depth_format: Mono16, depth_scale_mm: 0.05", "set fx_px: the camera has no Scan3dFocalLength"},
      // A range as Coord3D_C16 (the default), which the fake camera cannot send: Aravis' message.
      {"depth_scale_mm: 0.05, fx_px: 1200, cx_px: 256, cy_px: 256", "pixel format Coord3D_C16"},
  };
  for (const auto& c : cases) {
    hal::AssembledDevices dev;
    const hal::SiteConfig site = scenarios::parseSiteFile(
        std::string("clock: sim\ndevices:\n  camera3d: {backend: aravis, id: Fake_1, ") + c.settings + "}\n", "plant.yaml");
    ASSERT_EQ(hal::builtinRegistry().assemble(site, &line, dev), "") << c.settings;
    EXPECT_EQ(dev.camera3d->open(), Status::kDeviceError) << c.settings;
    EXPECT_NE(dev.camera3d->lastError().find(c.why), std::string::npos) << dev.camera3d->lastError();
  }
}

// The line controller on the plant's backends, as `billetmark line` runs it: Aravis' fake camera
// for the 2D cameras and the 3D camera, a Modbus server for each encoder, the I/O and the robot
// cell, and the wall clock. The fake camera sends frames without the encoder count a plant
// camera latches in its chunk data: the controller says so, once, instead of passing them over.
TEST_F(PlantBackends, TheLineControllerRunsOnThePlantsBackends) {
  hal::enableAravisFakeCamera();
  ModbusServer e1, e2, io, arm;
  CellEmulator cell(arm, /*take_ms=*/20, /*move_ms=*/50);
  io.setDiscreteInput(0, true);  // a billet at the detection station
  const auto port = [](const ModbusServer& s) { return std::to_string(s.port()); };
  const hal::SiteConfig site = scenarios::parseSiteFile(
      "site: bench\nclock: steady\ndevices:\n"
      "  camera_a: {backend: aravis, id: Fake_1}\n"
      "  camera_b: {backend: aravis, id: Fake_1}\n"
      "  camera3d: {backend: aravis, id: Fake_1, depth_format: Mono16, depth_scale_mm: 0.05, fx_px: 1200, cx_px: 256, cy_px: 256}\n"
      "  e1: {backend: modbus, address: 127.0.0.1, port: " + port(e1) + ", register: 0, counts_per_mm: 4.0}\n"
      "  e2: {backend: modbus, address: 127.0.0.1, port: " + port(e2) + ", register: 0, counts_per_mm: 4.0}\n"
      "  io: {backend: modbus, address: 127.0.0.1, port: " + port(io) + ", eye_detection: 0, eye_camera3d: 1, eye_chalk: 2}\n"
      "  manipulator: {backend: modbus, address: 127.0.0.1, port: " + port(arm) + "}\n",
      "bench.yaml");
  hal::AssembledDevices plant;
  ASSERT_EQ(hal::builtinRegistry().assemble(site, nullptr, plant), "");
  app::TrialSpec spec = app::scenarioTrialSpec(
      scenarios::loadScenario(std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml", {}));
  app::CalibrationOutcome cal;
  cal.static_calibrated = false;  // a plant calibrated for the 3D camera only
  // Recorded as `billetmark line --record` does, and played back below.
  const std::string session = testing::TempDir() + "/billetmark_plant_session_" + std::to_string(::getpid());
  std::filesystem::remove_all(session);
  std::string rec_err;
  auto recorder = hal::SessionRecorder::create(session, plant, rec_err);
  ASSERT_TRUE(recorder) << rec_err;
  const hal::AssembledDevices& rec = recorder->devices();
  line::LineController ctl(app::trialControllerConfig(spec, cal),
                           {rec.clock, rec.camera_a, rec.camera_b, rec.camera3d, rec.e1, rec.e2, rec.manipulator,
                            rec.io});
  // Until both cameras' frames have reached the controller (at most a minute), and a while
  // after, so that a camera that said it twice would show.
  auto saidBy = [&](const hal::Camera2D* cam) {
    int n = 0;
    for (const auto& p : ctl.frameProblems())
      n += p.rfind("camera " + cam->name() + " frame ", 0) == 0 && p.find("no encoder count latched") != std::string::npos;
    return n;
  };
  long done_event = -1;
  double both_at = -1.0;
  const double t_end = plant.clock->nowS() + 60.0;
  EXPECT_EQ(ctl.run(t_end,
                    [&] {
                      if (both_at < 0 && saidBy(plant.camera_a) > 0 && saidBy(plant.camera_b) > 0)
                        both_at = plant.clock->nowS();
                      const bool done = both_at >= 0 && plant.clock->nowS() > both_at + 0.5;
                      if (done && done_event < 0) done_event = recorder->clockEvents();
                      return done;
                    }),
            "");
  ASSERT_EQ(recorder->finish(), "");
  EXPECT_EQ(saidBy(plant.camera_a), 1) << "camera_a's frames reached the controller, and it said so once";
  EXPECT_EQ(saidBy(plant.camera_b), 1);
  EXPECT_TRUE(ctl.flaws().empty());
  EXPECT_EQ(cell.moves(), 0) << "nothing to chalk, no move";

  // The plant's session played back: the wall clock's waits, the frames and every answer as
  // they were, so the controller does exactly the same (its frame problems included).
  std::string open_err;
  const auto replay = hal::SessionReplay::open(session, open_err);
  ASSERT_TRUE(replay) << open_err;
  const hal::AssembledDevices& r = replay->devices();
  line::LineController again(app::trialControllerConfig(spec, cal),
                             {r.clock, r.camera_a, r.camera_b, r.camera3d, r.e1, r.e2, r.manipulator, r.io});
  EXPECT_EQ(again.run(t_end, [&] { return replay->clockEvents() >= done_event; }), "");
  EXPECT_EQ(replay->callsDiverged(), 0) << (replay->divergences().empty() ? "" : replay->divergences().front());
  EXPECT_GT(replay->callsReplayed(), 100);
  EXPECT_TRUE(replay->unreplayed().empty()) << replay->unreplayed().front();
  EXPECT_EQ(again.frameProblems(), ctl.frameProblems());
  std::filesystem::remove_all(session);
}

namespace {
/// The line controller on the plant devices of `site_text`, run for 1 s of the steady clock: its
/// error (or why the site could not be assembled), with the devices in `plant` for their names.
std::string runLineOnSite(const std::string& site_text, hal::AssembledDevices& plant) {
  const hal::SiteConfig site = scenarios::parseSiteFile(site_text, "bench.yaml");
  hal::enableAravisFakeCamera();
  const std::string assembled = hal::builtinRegistry().assemble(site, nullptr, plant);
  if (!assembled.empty()) return "the site was not assembled: " + assembled;
  app::TrialSpec spec = app::scenarioTrialSpec(
      scenarios::loadScenario(std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml", {}));
  app::CalibrationOutcome cal;
  cal.static_calibrated = false;
  line::LineController ctl(app::trialControllerConfig(spec, cal),
                           {plant.clock, plant.camera_a, plant.camera_b, plant.camera3d, plant.e1, plant.e2,
                            plant.manipulator, plant.io});
  return ctl.run(plant.clock->nowS() + 1.0);
}
}  // namespace

// The Aravis backend's own message starts with the device's name; the controller says it once.
TEST_F(PlantBackends, TheLineControllerNamesADeviceThatDidNotOpenOnce) {
  hal::AssembledDevices plant;
  const std::string err = runLineOnSite(
      "clock: steady\ndevices:\n"
      "  camera_a: {backend: aravis, id: Basler-0000}\n  camera_b: {backend: aravis, id: Fake_1}\n"
      "  camera3d: {backend: aravis, id: Fake_1, depth_format: Mono16, depth_scale_mm: 0.05, fx_px: 1200, cx_px: 256, cy_px: 256}\n"
      "  e1: {backend: modbus, address: 127.0.0.1, port: 1, register: 0, counts_per_mm: 4.0}\n"
      "  e2: {backend: modbus, address: 127.0.0.1, port: 1, register: 2, counts_per_mm: 4.0}\n"
      "  io: {backend: modbus, address: 127.0.0.1, port: 1}\n  manipulator: {backend: modbus, address: 127.0.0.1, port: 1}\n",
      plant);
  ASSERT_TRUE(plant.camera_a) << err;
  const std::string name = plant.camera_a->name();
  EXPECT_NE(err.find("device " + name + " could not be opened: device_error: no camera 'Basler-0000'"), std::string::npos)
      << err;
  EXPECT_EQ(err.find(name, err.find(name) + name.size()), std::string::npos) << err;
}

TEST_F(PlantBackends, TheLineControllerSaysWhichPlantDeviceDidNotStart) {
  ModbusServer e2, io, arm;
  hal::AssembledDevices plant;
  const std::string err = runLineOnSite(
      "clock: steady\ndevices:\n"
      "  camera_a: {backend: aravis, id: Fake_1}\n  camera_b: {backend: aravis, id: Fake_1}\n"
      "  camera3d: {backend: aravis, id: Fake_1, depth_format: Mono16, depth_scale_mm: 0.05, fx_px: 1200, cx_px: 256, cy_px: 256}\n"
      "  e1: {backend: modbus, address: 127.0.0.1, port: 1, register: 0, counts_per_mm: 4.0}\n"
      "  e2: {backend: modbus, address: 127.0.0.1, port: " + std::to_string(e2.port()) + ", register: 0, counts_per_mm: 4.0}\n"
      "  io: {backend: modbus, address: 127.0.0.1, port: " + std::to_string(io.port()) + ", eye_detection: 0, eye_camera3d: 1, eye_chalk: 2}\n"
      "  manipulator: {backend: modbus, address: 127.0.0.1, port: " + std::to_string(arm.port()) + "}\n",
      plant);
  ASSERT_TRUE(plant.e1) << err;
  EXPECT_NE(err.find("device " + plant.e1->name() + " could not be opened: device_error: cannot connect to 127.0.0.1:1"),
            std::string::npos)
      << err;
}

namespace {
/// The line controller of the nominal scenario (calibrated for the 3D camera only) on the twin's
/// devices, with `e1` and `e2` in place of its encoders.
std::unique_ptr<line::LineController> controllerOnTwin(hal::SimLine& twin, hal::Encoder* e1, hal::Encoder* e2,
                                                       const std::vector<std::string>& set = {}) {
  const app::TrialSpec spec = app::scenarioTrialSpec(
      scenarios::loadScenario(std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml", set));
  app::CalibrationOutcome cal;
  cal.static_calibrated = false;
  return std::make_unique<line::LineController>(
      app::trialControllerConfig(spec, cal),
      line::LineDevices{&twin.clock(), &twin.cameraA(), &twin.cameraB(), &twin.camera3d(), e1, e2, &twin.manipulator(),
                        &twin.io()});
}
}  // namespace

namespace {
/// A device of the twin's behind a wrapper that changes one of its calls: the rest goes to `in`.
template <class Device>
struct Forwarding : Device {
  Device* in = nullptr;
  explicit Forwarding(Device& d) : in(&d) {}
  const std::string& name() const override { return in->name(); }
  std::string lastError() const override { return in->lastError(); }
  Status open() override { return in->open(); }
  Status close() override { return in->close(); }
  Status start() override { return in->start(); }
  Status stop() override { return in->stop(); }
};

/// One of the twin's encoders, whose reads time out from `fail_from_s` to `fail_to_s` of the
/// line's clock, and whose latch answers `latch_answer` when it is set.
struct TwinEncoder : Forwarding<hal::Encoder> {
  hal::Clock* clock = nullptr;
  double fail_from_s = 0.0, fail_to_s = 0.0;
  std::optional<hal::Result<hal::EncoderLatch>> latch_answer;
  int failed = 0, latch_reads = 0;
  TwinEncoder(hal::Encoder& e, hal::Clock& c) : Forwarding(e), clock(&c) {}
  hal::Result<hal::EncoderSample> read() override {
    const double t = clock->nowS();
    if (t >= fail_from_s && t < fail_to_s) {
      ++failed;
      return hal::Result<hal::EncoderSample>::failure(Status::kTimeout, "no answer within 100 ms");
    }
    return in->read();
  }
  double countsPerMm() const override { return in->countsPerMm(); }
  hal::Result<hal::EncoderLatch> latch() override {
    ++latch_reads;
    return latch_answer ? *latch_answer : in->latch();
  }
};
}  // namespace

// A latch that does not answer, or answers with an edge that is not the one the eye just showed
// (far behind the count, or of the other direction), is not taken: the edge is placed at the
// count read, and the operator is told which encoder and why, once.
TEST_F(PlantBackends, TheControllerSaysWhyAnEncodersLatchCannotBeUsed) {
  struct Case {
    const char* what;
    hal::Result<hal::EncoderLatch> answer;
    const char* said;
  };
  const Case cases[] = {
      {"a latch that times out", hal::Result<hal::EncoderLatch>::failure(Status::kTimeout, "no answer"),
       "its latch could not be read: timeout: no answer"},
      {"an old edge, 250 m back", hal::Result<hal::EncoderLatch>::success({-1000000, true, 7}),
       "counts behind the count read, more than a billet travels between two readings of the eye"},
      {"a falling edge", hal::Result<hal::EncoderLatch>::success({0, false, 7}), "its last latched edge was falling"},
  };
  for (const Case& k : cases) {
    const auto& answer = k.answer;
    SCOPED_TRACE(k.what);
    hal::SimLine twin{hal::SimLineConfig{}, 7};
    sim::BilletGeometry g;
    g.length_m = 6.0;
    twin.twin().addBillet(g, {}, -0.05);
    TwinEncoder e1(twin.e1(), twin.clock());
    e1.latch_answer = answer;
    const auto ctl = controllerOnTwin(twin, &e1, &twin.e2());
    ASSERT_EQ(ctl->run(1.0), "");
    EXPECT_EQ(e1.latch_reads, 1) << "read once, at the head's edge";
    int said = 0;
    for (const auto& a : ctl->alarms()) {
      if (a.rfind("encoder " + e1.name() + ": the eye's rising edge is placed at the count read: ", 0) != 0) continue;
      ++said;
      EXPECT_NE(a.find(k.said), std::string::npos) << a;
    }
    EXPECT_EQ(said, 1);
  }
}

// A latch that timed out is not read again for sensors.latch_retry_s (30 s by default): a 2 m
// billet's tail edge, 10 s after its head's, is placed at the count read without asking the
// latch; with a 5 s retry the latch is asked again there.
TEST_F(PlantBackends, ALatchThatTimedOutIsAskedAgainAfterItsRetryInterval) {
  for (const double retry_s : {30.0, 5.0}) {
    SCOPED_TRACE(retry_s);
    hal::SimLine twin{hal::SimLineConfig{}, 7};
    sim::BilletGeometry g;
    g.length_m = 2.0;
    twin.twin().addBillet(g, {}, -0.05);
    TwinEncoder e1(twin.e1(), twin.clock());
    e1.latch_answer = hal::Result<hal::EncoderLatch>::failure(Status::kTimeout, "no answer");
    std::ostringstream key;
    key << "sensors.latch_retry_s=" << retry_s;
    const auto ctl = controllerOnTwin(twin, &e1, &twin.e2(), {key.str()});
    ASSERT_EQ(ctl->run(12.0), "");
    EXPECT_EQ(e1.latch_reads, retry_s < 10.0 ? 2 : 1) << "asked at the head's edge, and at the tail's only after the retry";
    std::vector<std::string> said;
    for (const auto& a : ctl->alarms())
      if (a.find("its latch could not be read") != std::string::npos) said.push_back(a);
    ASSERT_EQ(said.size(), 1u) << "the same failure is said once";
    std::ostringstream retry;
    retry << "it is not read again for " << retry_s << " s";
    EXPECT_NE(said[0].find(retry.str()), std::string::npos) << said[0];
  }
}

// An encoder that stops answering for 0.2 s (40 ticks) is said once, and once more when it
// answers again, with the reads that failed: not an alarm at every tick.
TEST_F(PlantBackends, AnEncoderThatStopsAnsweringIsSaidOnceAndAgainWhenItAnswers) {
  hal::SimLine twin{hal::SimLineConfig{}, 7};
  sim::BilletGeometry g;
  g.length_m = 6.0;
  twin.twin().addBillet(g, {}, -0.05);
  TwinEncoder e2(twin.e2(), twin.clock());
  e2.fail_from_s = 0.5;
  e2.fail_to_s = 0.7;
  const auto ctl = controllerOnTwin(twin, &twin.e1(), &e2);
  ASSERT_EQ(ctl->run(1.0), "");
  EXPECT_GE(e2.failed, 39) << "read at every tick";
  std::vector<std::string> said;
  for (const auto& a : ctl->alarms())
    if (a.rfind("encoder " + e2.name(), 0) == 0) said.push_back(a);
  ASSERT_EQ(said.size(), 2u) << (said.empty() ? "" : said.front());
  EXPECT_EQ(said[0], "encoder " + e2.name() + ": timeout: no answer within 100 ms (said once; and again when it answers)");
  EXPECT_EQ(said[1].rfind("encoder " + e2.name() + " answers again, after " + std::to_string(e2.failed) + " failed reads, at 0.50", 0), 0u)
      << said[1];
}

// E1 does not answer when the detection eye sees a billet's tail: the tail is placed by the
// speed E1 measured over the billet, from E1's last count, 0.75 s (150 mm) of travel before the
// tail. Placed further on (at three times the speed: 394 mm past the frames) the billet's last
// stretch would be said to be in no frame. (Placed short, at E1's last count, nothing here would
// show it: the flaw near the tail is complete before the eye sees the tail, and keeps its length.)
TEST_F(PlantBackends, ATailSeenWhileE1DoesNotAnswerIsPlacedByTheSpeedE1Measured) {
  hal::SimLine twin{hal::SimLineConfig{}, 7};
  sim::BilletGeometry g;
  g.length_m = 6.0;
  sim::FlawLine f;
  f.id = 1;
  f.face = sim::BilletFace::kA;
  f.across_m = 0.07;
  f.start_m = 5.6;
  f.length_m = 0.35;
  f.width_m = 0.0015;
  twin.twin().addBillet(g, {f}, -0.05);  // its tail at the eye about 30.25 s in
  TwinEncoder e1(twin.e1(), twin.clock());
  e1.fail_from_s = 29.5;
  e1.fail_to_s = 31.5;
  const auto ctl = controllerOnTwin(twin, &e1, &twin.e2());
  ASSERT_EQ(ctl->run(33.0), "");
  ASSERT_GT(e1.failed, 0) << "E1 was read while failing";
  const auto& al = ctl->alarms();
  auto has = [&](const std::string& t) {
    return std::any_of(al.begin(), al.end(), [&](const std::string& a) { return a.find(t) != std::string::npos; });
  };
  EXPECT_TRUE(has("the detection eye saw billet 0's tail while encoder " + e1.name() +
                  " did not answer: its tail is placed by its speed from E1's last count"));
  // With no billet at the eye E1 is not read again: the run's end says it had not answered.
  EXPECT_TRUE(has("encoder " + e1.name() + " had not answered again by the end of the run, after "));
  for (const std::string& p : ctl->frameProblems())
    EXPECT_EQ(p.find("were in no frame"), std::string::npos) << "the tail placed where the frames reached: " << p;
  ASSERT_EQ(ctl->flaws().size(), 1u);
  const line::FlawRecord& r = ctl->flaws().front();
  EXPECT_NEAR(r.detection.start_mm, f.start_m * 1e3, 3.0);
  EXPECT_NEAR(r.detection.length_mm, f.length_m * 1e3, 6.0);
}

namespace {
/// The twin's 3D camera, its frames stamped shift_s later than they were exposed.
struct ShiftedCamera3D : Forwarding<hal::Camera3D> {
  double shift_s = 0.0;
  ShiftedCamera3D(hal::Camera3D& c, double shift) : Forwarding(c), shift_s(shift) {}
  Status trigger() override { return in->trigger(); }
  hal::Result<hal::Frame3D> fetch(double timeout_s) override {
    hal::Result<hal::Frame3D> f = in->fetch(timeout_s);
    if (f.ok()) f.value->timestamp_s += shift_s;
    return f;
  }
};
}  // namespace

// A 3D frame stamped after it was fetched (a site's exposure_delay_ms longer than the
// acquisition), or well before its trigger (a camera off the line's clock), cannot say when it
// was exposed: the flaw is placed as exposed at the trigger and relocalized, and the frame
// problem is said once.
TEST_F(PlantBackends, A3dFrameStampedOutsideItsAcquisitionIsPlacedAtItsTriggerAndSaidOnce) {
  const struct { double shift_s; const char* said; } cases[] = {
      {5.0, "after it was fetched (is its exposure_delay_ms longer than its acquisition?)"},
      {-1.0, "before its trigger (is it on the line's clock?)"}};
  for (const auto& k : cases) {
    SCOPED_TRACE(k.said);
    hal::SimLineConfig c;
    c.twin.line.roller_surface_speed_m_s = 1.0;
    hal::SimLine twin{c, 7};
    sim::BilletGeometry g;
    g.length_m = 6.0;
    std::vector<sim::FlawLine> flaws;
    for (int i = 0; i < 2; ++i) {
      sim::FlawLine f;
      f.id = i + 1;
      f.face = sim::BilletFace::kA;
      f.across_m = 0.05;
      f.start_m = 0.6 + 1.5 * i;
      f.length_m = 0.2;
      f.width_m = 0.0015;
      flaws.push_back(f);
    }
    twin.twin().addBillet(g, flaws, -0.05);
    ShiftedCamera3D cam(twin.camera3d(), k.shift_s);
    app::TrialSpec spec = app::scenarioTrialSpec(
        scenarios::loadScenario(std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml", {"line.speed_m_s=1"}));
    app::CalibrationOutcome cal;
    cal.static_calibrated = false;
    line::LineController ctl(app::trialControllerConfig(spec, cal),
                             line::LineDevices{&twin.clock(), &twin.cameraA(), &twin.cameraB(), &cam, &twin.e1(),
                                               &twin.e2(), &twin.manipulator(), &twin.io()});
    ASSERT_EQ(ctl.run(16.0), "");
    int said = 0;
    for (const std::string& p : ctl.frameProblems()) {
      if (p.find("a frame stamped") == std::string::npos) continue;
      ++said;
      EXPECT_NE(p.find(k.said), std::string::npos) << p;
      EXPECT_NE(p.find("placed as exposed at the trigger (said once)"), std::string::npos) << p;
    }
    EXPECT_EQ(said, 1);
    ASSERT_EQ(ctl.flaws().size(), 2u);
    for (const line::FlawRecord& r : ctl.flaws()) {
      SCOPED_TRACE("flaw " + std::to_string(r.id));
      ASSERT_TRUE(r.start_past_plane_m.has_value());
      EXPECT_GE(*r.start_past_plane_m, 0.0);
      EXPECT_LE(*r.start_past_plane_m, 1.0 * spec.controller.tick_s + 1e-3) << "at the trigger: a tick's travel at most";
      EXPECT_DOUBLE_EQ(r.t_exposure_s, r.t_capture_s);
      EXPECT_TRUE(r.p_cam.has_value()) << "relocalized: " << r.reason;
      EXPECT_NE(r.outcome, line::Outcome::kPending) << "every flaw ends with an outcome";
    }
  }
}

// E2 does not answer when the 3D camera's eye sees a 12 m billet's head: none of its flaws can be
// placed under the 3D camera or the chalk. The flaw detected before (1 m behind the head) is left
// unmarked then, the one detected after (10.8 m behind it) when it is detected; each with the
// reason, neither lost.
TEST_F(PlantBackends, AHeadAtThe3DCameraWhileE2DoesNotAnswerLeavesItsFlawsUnmarkedWithTheReason) {
  hal::SimLine twin{hal::SimLineConfig{}, 7};
  sim::BilletGeometry g;
  g.length_m = 12.0;
  sim::FlawLine before, after;
  before.id = 1;
  before.face = sim::BilletFace::kA;
  before.start_m = 1.0;
  before.width_m = 0.0015;
  after = before;
  after.id = 2;
  after.face = sim::BilletFace::kB;
  after.start_m = 10.8;
  twin.twin().addBillet(g, {before, after}, -0.05);  // its head at the 3D camera's eye about 50 s in
  TwinEncoder e2(twin.e2(), twin.clock());
  e2.fail_from_s = 49.0;
  e2.fail_to_s = 52.0;
  const auto ctl = controllerOnTwin(twin, &twin.e1(), &e2);
  ASSERT_EQ(ctl->run(63.0), "");
  ASSERT_GT(e2.failed, 0) << "E2 was read while failing";
  const std::string why = "its billet's head reached the 3D camera while encoder " + e2.name() + " did not answer";
  ASSERT_EQ(ctl->flaws().size(), 2u);
  for (const line::FlawRecord& r : ctl->flaws()) {
    SCOPED_TRACE(r.detection.start_mm);
    EXPECT_EQ(r.outcome, line::Outcome::kUnmarked);
    EXPECT_EQ(r.reason.rfind(why, 0), 0u) << r.reason;
  }
  EXPECT_LT(ctl->flaws()[0].t_detected_s, 50.0);
  EXPECT_GT(ctl->flaws()[1].t_detected_s, 50.5);
  int said = 0;
  for (const auto& a : ctl->alarms()) said += a.find(why) != std::string::npos;
  EXPECT_EQ(said, 2) << "once for each flaw";
}

// E1 does not answer when the detection eye sees the second billet's head: the billet is placed
// at E1's last count (E1 stands still between billets), so it keeps its place in the line's
// order, and the operator is told; E1 answering again, and the reads lost, are said too.
TEST_F(PlantBackends, AHeadSeenWhileE1DoesNotAnswerIsPlacedAtItsLastCount) {
  hal::SimLineConfig c;
  c.trigger_every_mm = 1000.0;  // few frames: only the billets' edges matter here
  hal::SimLine twin{c, 7};
  sim::BilletGeometry g;
  g.length_m = 6.0;
  twin.twin().addBillet(g, {}, -0.05);
  twin.twin().addBillet(g, {}, -0.05 - 6.0 - 0.3);  // its head at the eye about 31.8 s in
  TwinEncoder e1(twin.e1(), twin.clock());
  e1.fail_from_s = 31.0;
  e1.fail_to_s = 33.0;
  const auto ctl = controllerOnTwin(twin, &e1, &twin.e2());
  ASSERT_EQ(ctl->run(34.0), "");
  ASSERT_GT(e1.failed, 0) << "E1 was read while failing";
  const auto& al = ctl->alarms();
  auto has = [&](const std::string& t) {
    return std::any_of(al.begin(), al.end(), [&](const std::string& a) { return a.find(t) != std::string::npos; });
  };
  EXPECT_TRUE(has("the detection eye saw a billet's head while encoder " + e1.name() +
                  " did not answer: it is placed at E1's last count"));
  EXPECT_TRUE(has("encoder " + e1.name() + " answers again, after "));
  EXPECT_FALSE(has("whose head was not placed"));
}

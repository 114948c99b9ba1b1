// The device registry and site files: backends by name, sim by default, clear refusals, and a
// backend added from outside used in place of the twin's device without touching the rest.
#include <gtest/gtest.h>

#include <string>

#include "hal/registry.hpp"
#include "hal/sim_line.hpp"
#include "scenarios/config_error.hpp"
#include "scenarios/site_file.hpp"

using namespace billetmark;
using hal::Role;

namespace {

/// A 3D camera that never delivers: what a site's own backend could be.
class OfflineCamera3D : public hal::Camera3D {
 public:
  explicit OfflineCamera3D(std::string address)
      : address_(std::move(address)), name_("offline 3D camera at " + address_) {}
  const std::string& name() const override { return name_; }
  hal::Status open() override { return hal::Status::kOk; }
  hal::Status close() override { return hal::Status::kOk; }
  hal::Status start() override { return hal::Status::kOk; }
  hal::Status stop() override { return hal::Status::kOk; }
  hal::Status trigger() override { return hal::Status::kDeviceError; }
  hal::Result<hal::Frame3D> fetch(double) override {
    return hal::Result<hal::Frame3D>::failure(hal::Status::kTimeout, "offline");
  }
  const std::string& address() const { return address_; }

 private:
  std::string address_, name_;
};

struct Registry : ::testing::Test {
  hal::SimLine line{hal::SimLineConfig{}, 7};
};

}  // namespace

TEST_F(Registry, DefaultSiteIsTheTwinsOwnDevices) {
  hal::AssembledDevices d;
  ASSERT_EQ(hal::builtinRegistry().assemble(hal::SiteConfig{}, &line, d), "");
  EXPECT_EQ(d.clock, &line.clock());
  EXPECT_EQ(d.camera_a, &line.cameraA());
  EXPECT_EQ(d.camera_b, &line.cameraB());
  EXPECT_EQ(d.camera3d, &line.camera3d());
  EXPECT_EQ(d.e1, &line.e1());
  EXPECT_EQ(d.e2, &line.e2());
  EXPECT_EQ(d.manipulator, &line.manipulator());
  EXPECT_EQ(d.io, &line.io());
  EXPECT_TRUE(d.owned.empty());
}

TEST_F(Registry, UnknownBackendNamesTheDeviceAndTheBackendsThereAre) {
  hal::SiteConfig site;
  site.origin = "plant.yaml";
  site.devices[Role::kCamera3D].backend = "replay";
  site.devices[Role::kCamera3D].where = "plant.yaml:4";
  hal::AssembledDevices d;
  const std::string err = hal::builtinRegistry().assemble(site, &line, d);
  EXPECT_NE(err.find("plant.yaml:4: devices.camera3d: no backend 'replay'"), std::string::npos) << err;
  EXPECT_NE(err.find("there are: aravis, sim"), std::string::npos) << err;
  EXPECT_EQ(d.camera_a, nullptr) << "nothing half-assembled on failure";
}

TEST_F(Registry, ABackendAddedFromOutsideReplacesOneDevice) {
  hal::Registry reg = hal::builtinRegistry();
  ASSERT_EQ(reg.add("offline", {Role::kCamera3D},
                    [](const hal::BackendContext& ctx, std::string& error) -> hal::DeviceHandle {
                      const auto it = ctx.choice.settings.find("address");
                      if (it == ctx.choice.settings.end()) {
                        error = "address missing";
                        return {};
                      }
                      return {nullptr, std::make_unique<OfflineCamera3D>(it->second)};
                    }),
            "");
  EXPECT_EQ(reg.backends(Role::kCamera3D), (std::vector<std::string>{"aravis", "offline", "sim"}));
  EXPECT_EQ(reg.backends(Role::kE1), (std::vector<std::string>{"modbus", "sim"}));

  hal::SiteConfig site;
  site.devices[Role::kCamera3D].backend = "offline";
  hal::AssembledDevices d;
  EXPECT_NE(reg.assemble(site, &line, d).find("address missing"), std::string::npos);

  site.devices[Role::kCamera3D].settings["address"] = "192.168.10.21";
  ASSERT_EQ(reg.assemble(site, &line, d), "");
  auto* cam = dynamic_cast<OfflineCamera3D*>(d.camera3d);
  ASSERT_NE(cam, nullptr);
  EXPECT_EQ(cam->address(), "192.168.10.21");
  EXPECT_EQ(d.camera3d->trigger(), hal::Status::kDeviceError);
  EXPECT_EQ(d.owned.size(), 1u);
  EXPECT_EQ(d.camera_a, &line.cameraA()) << "the other devices stay the twin's";
}

TEST_F(Registry, ABackendOfTheWrongKindIsRefused) {
  hal::Registry reg = hal::builtinRegistry();
  ASSERT_EQ(reg.add("camera_as_io", {Role::kIo},
                    [](const hal::BackendContext&, std::string&) -> hal::DeviceHandle {
                      return {nullptr, std::make_unique<OfflineCamera3D>("x")};
                    }),
            "");
  EXPECT_NE(reg.add("sim", {Role::kE1}, [](const hal::BackendContext&, std::string&) { return hal::DeviceHandle{}; }),
            "")
      << "a name is registered once per device";
  hal::SiteConfig site;
  site.devices[Role::kIo].backend = "camera_as_io";
  hal::AssembledDevices d;
  EXPECT_NE(reg.assemble(site, &line, d).find("devices.io (camera_as_io): the backend made a device of another kind"),
            std::string::npos);
}

TEST_F(Registry, TwinDevicesNeedTheTwinAndItsClock) {
  hal::SiteConfig site;
  site.clock = "steady";
  hal::AssembledDevices d;
  EXPECT_NE(hal::builtinRegistry().assemble(site, &line, d).find("set clock: sim"), std::string::npos);
  EXPECT_NE(hal::builtinRegistry().assemble(hal::SiteConfig{}, nullptr, d).find("needs the twin"), std::string::npos);
  site.clock = "sundial";
  EXPECT_NE(hal::builtinRegistry().assemble(site, &line, d).find("no clock 'sundial' (there are: sim, steady)"),
            std::string::npos);
}

TEST(SiteFile, ReadsBackendsSettingsAndWhereEachWasChosen) {
  const hal::SiteConfig s = scenarios::parseSiteFile(
      "site: line-2\n"
      "clock: steady\n"
      "devices:\n"
      "  camera_a: sim\n"
      "  camera3d:\n"
      "    backend: aravis\n"
      "    address: 192.168.10.21\n",
      "line2.yaml");
  EXPECT_EQ(s.name, "line-2");
  EXPECT_EQ(s.clock, "steady");
  EXPECT_EQ(s.choice(Role::kCameraA).backend, "sim");
  EXPECT_EQ(s.choice(Role::kCamera3D).backend, "aravis");
  EXPECT_EQ(s.choice(Role::kCamera3D).settings.at("address"), "192.168.10.21");
  EXPECT_EQ(s.choice(Role::kCamera3D).where, "line2.yaml:5");
  EXPECT_EQ(s.choice(Role::kManipulator).backend, "sim") << "a device not listed is the twin's";
}

TEST(SiteFile, RefusesWhatItCannotRead) {
  auto error = [](const std::string& yaml) {
    try {
      scenarios::parseSiteFile(yaml, "s.yaml");
    } catch (const scenarios::ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_NE(error("devices:\n  camera_c: sim\n").find("s.yaml:2: devices.camera_c: unknown device"),
            std::string::npos);
  EXPECT_NE(error("devices:\n  io:\n    address: 10.0.0.2\n").find("devices.io.backend: missing"), std::string::npos);
  EXPECT_NE(error("devices:\n  io: [sim]\n").find("devices.io"), std::string::npos);
  EXPECT_NE(error("plant: 2\n").find("plant: unknown key"), std::string::npos);
  EXPECT_NE(error("devices: [\n").find("not valid YAML"), std::string::npos);
}

#pragma once
// Device backends by name. A site file says, for each device of the line, which backend drives
// it (`sim` unless it says otherwise) and with what settings (an address, a serial number);
// the registry turns that into the devices the controller takes. A backend added later
// (`aravis`, `modbus`, `replay`) registers a factory here; the controller does not change.

#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "hal/devices.hpp"

namespace billetmark::hal {

class SimLine;

/// The devices of one line, each a role the controller knows.
enum class Role { kCameraA, kCameraB, kCamera3D, kE1, kE2, kManipulator, kIo };
inline constexpr Role kAllRoles[] = {Role::kCameraA, Role::kCameraB, Role::kCamera3D, Role::kE1,
                                     Role::kE2,      Role::kManipulator, Role::kIo};
/// Its key in the site file: camera_a, camera_b, camera3d, e1, e2, manipulator, io.
const char* toString(Role r);
bool parseRole(const std::string& s, Role& out);

/// A site file's choice for one device.
struct DeviceChoice {
  std::string backend = "sim";
  std::map<std::string, std::string> settings;  ///< backend-specific, as written
  std::string where;                            ///< "file:line" of the choice, for errors
};

struct SiteConfig {
  std::string name = "twin";
  std::string origin;                   ///< the site file, or "" for the built-in default
  std::string clock = "sim";            ///< sim (the twin's virtual time) or steady (wall time)
  std::map<Role, DeviceChoice> devices; ///< a role not listed is `sim`
  const DeviceChoice& choice(Role r) const;
};

/// What a factory gets to make one device.
struct BackendContext {
  Role role;
  const DeviceChoice& choice;
  const SiteConfig& site;
  SimLine* sim = nullptr;  ///< the twin, when the line has one
  Clock* clock = nullptr;  ///< the line's clock (made first): the devices' timestamps
};

/// A made device: borrowed from a shared backend (the twin owns its devices) or owned here.
struct DeviceHandle {
  Device* device = nullptr;
  std::unique_ptr<Device> owned;
};

/// The line's devices as assembled from a site file, typed for the controller.
struct AssembledDevices {
  Clock* clock = nullptr;
  Camera2D* camera_a = nullptr;
  Camera2D* camera_b = nullptr;
  Camera3D* camera3d = nullptr;
  Encoder* e1 = nullptr;
  Encoder* e2 = nullptr;
  Manipulator* manipulator = nullptr;
  IoBus* io = nullptr;
  std::vector<std::unique_ptr<Device>> owned;
};

class Registry {
 public:
  /// Makes the device of a role, or leaves `error` saying why not.
  using Factory = std::function<DeviceHandle(const BackendContext&, std::string& error)>;
  using ClockFactory = std::function<Clock*(SimLine* sim, std::string& error)>;

  /// Registers `backend` for the given roles; registering a name twice for a role is refused.
  std::string add(const std::string& backend, std::vector<Role> roles, Factory factory);
  std::string addClock(const std::string& name, ClockFactory factory);

  /// Backends that can drive a role, sorted.
  std::vector<std::string> backends(Role role) const;

  /// Every device of the site, or a message naming each device that could not be made and why
  /// (an unknown backend lists the ones there are; a device of the wrong kind is refused).
  std::string assemble(const SiteConfig& site, SimLine* sim, AssembledDevices& out) const;

 private:
  std::map<std::pair<Role, std::string>, Factory> factories_;
  std::map<std::string, ClockFactory> clocks_;
};

/// Registers the `steady` clock (wall time, for the plant).
void registerSteadyClock(Registry& registry);

/// Registers the `sim` backend (every role, on the SimLine of the context) and the `sim` clock
/// (in the hal_sim library).
void registerSimBackend(Registry& registry);

/// Registers the plant's backends (in the hal_plant library): `modbus` for the encoders (e1, e2),
/// the I/O (io) and the manipulator's cell controller over Modbus TCP (libmodbus), and `aravis`
/// for the 2D cameras (camera_a, camera_b) over GigE Vision (Aravis). Their settings:
/// hal/plant_backends.hpp.
void registerPlantBackends(Registry& registry);

/// A registry with every backend of this build: `sim`, `modbus`, `aravis`, the `sim` and
/// `steady` clocks (in the hal_sim library).
Registry builtinRegistry();

}  // namespace billetmark::hal

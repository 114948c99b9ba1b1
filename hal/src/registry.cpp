#include "hal/registry.hpp"

#include <algorithm>
#include <sstream>

namespace billetmark::hal {

const char* toString(Role r) {
  switch (r) {
    case Role::kCameraA: return "camera_a";
    case Role::kCameraB: return "camera_b";
    case Role::kCamera3D: return "camera3d";
    case Role::kE1: return "e1";
    case Role::kE2: return "e2";
    case Role::kManipulator: return "manipulator";
    case Role::kIo: return "io";
  }
  return "?";
}

bool parseRole(const std::string& s, Role& out) {
  for (Role r : kAllRoles) {
    if (s == toString(r)) {
      out = r;
      return true;
    }
  }
  return false;
}

const DeviceChoice& SiteConfig::choice(Role r) const {
  static const DeviceChoice kSim{};
  const auto it = devices.find(r);
  return it == devices.end() ? kSim : it->second;
}

std::string Registry::add(const std::string& backend, std::vector<Role> roles, Factory factory) {
  if (backend.empty() || !factory) return "a backend needs a name and a factory";
  for (Role r : roles) {
    if (factories_.count({r, backend})) return "backend " + backend + " is already registered for " + toString(r);
  }
  for (Role r : roles) factories_[{r, backend}] = factory;
  return {};
}

std::string Registry::addClock(const std::string& name, ClockFactory factory) {
  if (name.empty() || !factory) return "a clock needs a name and a factory";
  if (clocks_.count(name)) return "clock " + name + " is already registered";
  clocks_[name] = std::move(factory);
  return {};
}

std::vector<std::string> Registry::backends(Role role) const {
  std::vector<std::string> out;
  for (const auto& [key, f] : factories_)
    if (key.first == role) out.push_back(key.second);
  std::sort(out.begin(), out.end());
  return out;
}

namespace {
std::string joined(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ", ") + x;
  return s.empty() ? "none" : s;
}

template <class T>
T* as(Device* d) {
  return dynamic_cast<T*>(d);
}
}  // namespace

std::string Registry::assemble(const SiteConfig& site, SimLine* sim, AssembledDevices& out) const {
  out = AssembledDevices{};
  std::ostringstream problems;
  const std::string site_name = site.origin.empty() ? std::string("the built-in site") : site.origin;
  {
    const auto it = clocks_.find(site.clock);
    if (it == clocks_.end()) {
      std::vector<std::string> names;
      for (const auto& [n, f] : clocks_) names.push_back(n);
      problems << site_name << ": clock: no clock '" << site.clock << "' (there are: " << joined(names) << "); ";
    } else {
      std::string err;
      out.clock = it->second(sim, err);
      if (!out.clock) problems << site_name << ": clock " << site.clock << ": " << err << "; ";
    }
  }
  for (Role role : kAllRoles) {
    const DeviceChoice& c = site.choice(role);
    const std::string where = (c.where.empty() ? site_name : c.where) + ": devices." + toString(role);
    const auto it = factories_.find({role, c.backend});
    if (it == factories_.end()) {
      problems << where << ": no backend '" << c.backend << "' for it in this build (there are: "
               << joined(backends(role)) << "); ";
      continue;
    }
    std::string err;
    DeviceHandle h = it->second(BackendContext{role, c, site, sim, out.clock}, err);
    Device* d = h.owned ? h.owned.get() : h.device;
    if (!d) {
      problems << where << " (" << c.backend << "): " << (err.empty() ? "could not be made" : err) << "; ";
      continue;
    }
    bool typed = false;
    switch (role) {
      case Role::kCameraA: typed = (out.camera_a = as<Camera2D>(d)) != nullptr; break;
      case Role::kCameraB: typed = (out.camera_b = as<Camera2D>(d)) != nullptr; break;
      case Role::kCamera3D: typed = (out.camera3d = as<Camera3D>(d)) != nullptr; break;
      case Role::kE1: typed = (out.e1 = as<Encoder>(d)) != nullptr; break;
      case Role::kE2: typed = (out.e2 = as<Encoder>(d)) != nullptr; break;
      case Role::kManipulator: typed = (out.manipulator = as<Manipulator>(d)) != nullptr; break;
      case Role::kIo: typed = (out.io = as<IoBus>(d)) != nullptr; break;
    }
    if (!typed) {
      problems << where << " (" << c.backend << "): the backend made a device of another kind; ";
      continue;
    }
    if (h.owned) out.owned.push_back(std::move(h.owned));
  }
  std::string s = problems.str();
  if (!s.empty()) {
    s.resize(s.size() - 2);
    out = AssembledDevices{};
  }
  return s;
}

void registerSteadyClock(Registry& registry) {
  registry.addClock("steady", [](SimLine*, std::string&) -> Clock* {
    static SteadyClock clock;
    return &clock;
  });
}

}  // namespace billetmark::hal

// The `sim` backend of the registry: every device of the line from the twin's SimLine.
#include "hal/registry.hpp"
#include "hal/sim_line.hpp"

namespace billetmark::hal {

void registerSimBackend(Registry& registry) {
  registry.addClock("sim", [](SimLine* sim, std::string& error) -> Clock* {
    if (!sim) {
      error = "the sim clock needs the twin, and this line has none";
      return nullptr;
    }
    return &sim->clock();
  });
  registry.add("sim", {std::begin(kAllRoles), std::end(kAllRoles)},
               [](const BackendContext& ctx, std::string& error) -> DeviceHandle {
                 if (!ctx.sim) {
                   error = "the sim backend needs the twin, and this line has none";
                   return {};
                 }
                 if (ctx.site.clock != "sim") {
                   error = "a device of the twin runs on the twin's clock: set clock: sim";
                   return {};
                 }
                 if (!ctx.choice.settings.empty()) {
                   error = "the sim backend takes no settings (" + ctx.choice.settings.begin()->first +
                           "): the scenario configures the twin";
                   return {};
                 }
                 SimLine& s = *ctx.sim;
                 switch (ctx.role) {
                   case Role::kCameraA: return {&s.cameraA(), nullptr};
                   case Role::kCameraB: return {&s.cameraB(), nullptr};
                   case Role::kCamera3D: return {&s.camera3d(), nullptr};
                   case Role::kE1: return {&s.e1(), nullptr};
                   case Role::kE2: return {&s.e2(), nullptr};
                   case Role::kManipulator: return {&s.manipulator(), nullptr};
                   case Role::kIo: return {&s.io(), nullptr};
                 }
                 return {};
               });
}

Registry builtinRegistry() {
  Registry r;
  registerSimBackend(r);
  registerSteadyClock(r);
  registerPlantBackends(r);
  return r;
}

}  // namespace billetmark::hal

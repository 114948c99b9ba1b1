#include "hal/plant_backends.hpp"

namespace billetmark::hal {

void registerModbusBackend(Registry& registry);
void registerAravisBackend(Registry& registry);

void registerPlantBackends(Registry& registry) {
  registerModbusBackend(registry);
  registerAravisBackend(registry);
}

}  // namespace billetmark::hal

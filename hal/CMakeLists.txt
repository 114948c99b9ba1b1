# Device interfaces (no backend), recorded sessions and their `replay` devices, and the `sim` backend on the twin and its sensors.
add_library(billetmark_hal src/devices.cpp src/registry.cpp src/session.cpp)
add_library(billetmark::hal ALIAS billetmark_hal)
target_include_directories(billetmark_hal PUBLIC include)
target_link_libraries(billetmark_hal PUBLIC Eigen3::Eigen opencv_core PRIVATE opencv_imgcodecs)
billetmark_warnings(billetmark_hal)

# The plant's backends: `modbus` (libmodbus) and `aravis` (Aravis), from pkg-config.
find_package(PkgConfig REQUIRED)
pkg_check_modules(ARAVIS REQUIRED IMPORTED_TARGET aravis-0.8)
pkg_check_modules(MODBUS REQUIRED IMPORTED_TARGET GLOBAL libmodbus)
add_library(billetmark_hal_plant src/plant_backends.cpp src/modbus_backend.cpp src/aravis_backend.cpp)
add_library(billetmark::hal_plant ALIAS billetmark_hal_plant)
target_link_libraries(billetmark_hal_plant PUBLIC billetmark::hal PRIVATE PkgConfig::ARAVIS PkgConfig::MODBUS)
billetmark_warnings(billetmark_hal_plant)

add_library(billetmark_hal_sim src/sim_line.cpp src/sim_backend.cpp)
add_library(billetmark::hal_sim ALIAS billetmark_hal_sim)
target_link_libraries(billetmark_hal_sim PUBLIC billetmark::hal billetmark::hal_plant billetmark::sim billetmark::render)
billetmark_warnings(billetmark_hal_sim)

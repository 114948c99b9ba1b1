# Device interfaces (no backend), and the `sim` backend on the twin and its sensors.
add_library(billetmark_hal src/devices.cpp src/registry.cpp)
add_library(billetmark::hal ALIAS billetmark_hal)
target_include_directories(billetmark_hal PUBLIC include)
target_link_libraries(billetmark_hal PUBLIC Eigen3::Eigen opencv_core)
billetmark_warnings(billetmark_hal)

add_library(billetmark_hal_sim src/sim_line.cpp src/sim_backend.cpp)
add_library(billetmark::hal_sim ALIAS billetmark_hal_sim)
target_link_libraries(billetmark_hal_sim PUBLIC billetmark::hal billetmark::sim billetmark::render)
billetmark_warnings(billetmark_hal_sim)

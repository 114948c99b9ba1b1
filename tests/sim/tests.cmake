# The twin's physics (paths relative to tests/). One executable, a file per concern; the
# helpers shared by them live in sim/twin_test_support.hpp.
billetmark_test(test_twin
  sim/test_twin_config.cpp
  sim/test_twin_geometry.cpp
  sim/test_twin_physics.cpp
  sim/test_twin_perturbations.cpp
  sim/test_twin_encoders.cpp
  sim/test_twin_manipulator.cpp)
target_include_directories(test_twin PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/sim)
target_link_libraries(test_twin PRIVATE billetmark::sim)
billetmark_warnings(test_twin)

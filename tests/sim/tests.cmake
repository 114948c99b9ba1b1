# The twin's physics (paths relative to tests/). One executable, a file per concern; the
# helpers shared by them live in sim/twin_test_support.hpp; test_groove_contact.cpp tests the
# roller contact alone.
billetmark_test(test_twin
  sim/test_twin_config.cpp
  sim/test_twin_geometry.cpp
  sim/test_twin_physics.cpp
  sim/test_twin_perturbations.cpp
  sim/test_twin_encoders.cpp
  sim/test_twin_manipulator.cpp
  sim/test_groove_contact.cpp)
# The contact test reaches the twin's private header and Bullet.
target_include_directories(test_twin PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/sim
                                             ${PROJECT_SOURCE_DIR}/sim/src)
target_link_libraries(test_twin PRIVATE billetmark::sim PkgConfig::BULLET)
billetmark_warnings(test_twin)

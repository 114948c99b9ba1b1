# The twin: the analytic 3D camera (exact ray casting of the billet, rollers and floor with a
# structured-light error model), and the physics of the line (Bullet in double precision, kept
# out of the public headers): rollers, billets, perturbations, encoders, manipulator and chalk.
add_library(billetmark_sim
  src/analytic_cloud.cpp
  src/billet_surface.cpp
  src/groove_contact.cpp
  src/twin.cpp
  src/twin_config.cpp)
add_library(billetmark::sim ALIAS billetmark_sim)
target_include_directories(billetmark_sim PUBLIC include)
target_link_libraries(billetmark_sim PUBLIC Eigen3::Eigen PRIVATE PkgConfig::BULLET)
billetmark_warnings(billetmark_sim)

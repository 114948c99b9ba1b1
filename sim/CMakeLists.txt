# The twin. So far: the analytic 3D camera (exact ray casting of the billet, rollers and floor
# with a structured-light error model), which tests, benchmarks and demos use as ground truth.
add_library(billetmark_sim src/analytic_cloud.cpp)
add_library(billetmark::sim ALIAS billetmark_sim)
target_include_directories(billetmark_sim PUBLIC include)
target_link_libraries(billetmark_sim PUBLIC Eigen3::Eigen)
billetmark_warnings(billetmark_sim)

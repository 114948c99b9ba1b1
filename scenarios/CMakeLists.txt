# The only code that reads YAML: it fills the other modules' config structs and refuses bad input
# with the file, line and key path.
add_library(billetmark_scenarios
  src/calibration_file.cpp
  src/intrinsics_file.cpp
  src/pipeline_config.cpp
  src/scenario.cpp
  src/site_file.cpp
  src/yaml_util.cpp)
add_library(billetmark::scenarios ALIAS billetmark_scenarios)
target_include_directories(billetmark_scenarios PUBLIC include)
target_link_libraries(billetmark_scenarios PUBLIC billetmark::pipeline billetmark::hal PRIVATE yaml-cpp)
billetmark_warnings(billetmark_scenarios)

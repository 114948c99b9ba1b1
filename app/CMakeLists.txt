# The line controller and its metrics, apart from the executable so that tests link them.
add_library(billetmark_line line/controller.cpp line/metrics.cpp)
add_library(billetmark::line ALIAS billetmark_line)
target_include_directories(billetmark_line PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(billetmark_line PUBLIC billetmark::hal billetmark::pipeline billetmark::sim
  PRIVATE opencv_imgcodecs)
billetmark_warnings(billetmark_line)

# A trial of the line in the twin, and the calibration procedures run in the twin.
add_library(billetmark_trial trial.cpp calibration_codec.cpp)
target_include_directories(billetmark_trial PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(billetmark_trial PUBLIC billetmark::line billetmark::hal_sim billetmark::scenarios)
billetmark_warnings(billetmark_trial)

# Units of work in forked worker processes (sweep), apart from the executable so that tests link it.
add_library(billetmark_process_pool process_pool.cpp)
target_include_directories(billetmark_process_pool PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
find_package(Threads REQUIRED)
target_link_libraries(billetmark_process_pool PUBLIC Threads::Threads)
billetmark_warnings(billetmark_process_pool)

add_executable(billetmark
  main.cpp
  cloud_io.cpp
  cmd_calibrate.cpp
  cmd_detect.cpp
  cmd_run.cpp
  cmd_replay.cpp
  cmd_line.cpp
  cmd_marks.cpp
  cmd_sweep.cpp
  run_support.cpp
  cmd_sim.cpp
  cmd_locate.cpp
  cmd_synth_cloud.cpp
  cmd_devices.cpp
  pairs_csv.cpp)
target_compile_definitions(billetmark PRIVATE BILLETMARK_VERSION="${PROJECT_VERSION}"
  BILLETMARK_SCENARIO_DIR="${PROJECT_SOURCE_DIR}/scenarios")
target_link_libraries(billetmark PRIVATE
  billetmark::pipeline billetmark::scenarios billetmark::sim billetmark_trial billetmark_process_pool
  CLI11::CLI11 nlohmann_json::nlohmann_json
  opencv_core opencv_imgcodecs opencv_imgproc
  ${PCL_LIBRARIES})
# PCL only for its PCD/PLY readers, in cloud_io.cpp.
target_include_directories(billetmark SYSTEM PRIVATE ${PCL_INCLUDE_DIRS} ${OpenCV_INCLUDE_DIRS})
billetmark_warnings(billetmark)

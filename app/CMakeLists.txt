add_executable(billetmark
  main.cpp
  cloud_io.cpp
  cmd_calibrate.cpp
  cmd_detect.cpp
  cmd_locate.cpp
  cmd_synth_cloud.cpp
  pairs_csv.cpp)
target_compile_definitions(billetmark PRIVATE BILLETMARK_VERSION="${PROJECT_VERSION}")
target_link_libraries(billetmark PRIVATE
  billetmark::pipeline billetmark::scenarios billetmark::sim
  CLI11::CLI11 nlohmann_json::nlohmann_json
  opencv_core opencv_imgcodecs opencv_imgproc
  ${PCL_LIBRARIES})
# PCL only for its PCD/PLY readers, in cloud_io.cpp.
target_include_directories(billetmark SYSTEM PRIVATE ${PCL_INCLUDE_DIRS} ${OpenCV_INCLUDE_DIRS})
billetmark_warnings(billetmark)

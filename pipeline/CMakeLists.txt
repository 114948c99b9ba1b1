add_library(billetmark_pipeline
  src/calibration.cpp
  src/descriptor.cpp
  src/detection.cpp
  src/face_common.cpp
  src/face_extraction_fast.cpp
  src/face_extraction_paper.cpp
  src/fusion.cpp
  src/geometry.cpp
  src/point_cloud.cpp
  src/projection.cpp
  src/section_turn.cpp
  src/mt_section.cpp
  src/marks.cpp)
add_library(billetmark::pipeline ALIAS billetmark_pipeline)
target_include_directories(billetmark_pipeline PUBLIC include)
target_link_libraries(billetmark_pipeline
  PUBLIC Eigen3::Eigen opencv_core
  PRIVATE opencv_imgproc opencv_features2d
  PRIVATE ${PCL_LIBRARIES})
# PCL stays private, and only src/face_extraction_paper.cpp includes it.
target_include_directories(billetmark_pipeline SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
billetmark_warnings(billetmark_pipeline)

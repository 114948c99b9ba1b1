# Procedural MT frames and descriptor pairs, shared by tests and benchmarks.
add_library(billetmark_test_support STATIC mt_generator.cpp)
target_include_directories(billetmark_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(billetmark_test_support PUBLIC opencv_core opencv_imgproc Eigen3::Eigen)
billetmark_warnings(billetmark_test_support)
add_executable(make_mt_frames make_mt_frames.cpp)
target_link_libraries(make_mt_frames PRIVATE billetmark_test_support opencv_imgcodecs)


# Suites of the twin's sensors (included from tests/CMakeLists.txt; paths relative to tests/).
find_package(VTK COMPONENTS CommonCore CommonDataModel IOXML REQUIRED)

billetmark_test(test_render
  render/test_render_scene.cpp
  render/test_render_mt.cpp
  render/test_render_depth.cpp
  render/test_render_vtk.cpp
  render/test_mt_sensor.cpp
  render/test_texture_field.cpp)
target_link_libraries(test_render PRIVATE billetmark::render billetmark::sim ${VTK_LIBRARIES})
# render/src for the sensor model's internal header (test_mt_sensor.cpp).
target_include_directories(test_render PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/render ${PROJECT_SOURCE_DIR}/render/src)
billetmark_warnings(test_render)

# Sample images to look at (not a test): render_samples [folder].
add_executable(render_samples render/render_samples.cpp)
target_link_libraries(render_samples PRIVATE billetmark::render ${OpenCV_LIBS})
target_include_directories(render_samples PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/render)
billetmark_warnings(render_samples)

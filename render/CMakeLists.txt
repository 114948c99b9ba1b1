# Off-screen sensors of the twin (OSMesa, llvmpipe): 2D MT images, 3D depth and intensity; VTK
# export for ParaView; PNG helpers. GL, VTK and OpenCV stay out of the public headers.
find_package(VTK COMPONENTS CommonCore CommonDataModel IOXML REQUIRED)

add_library(billetmark_render
  src/billet_surface.cpp
  src/cameras.cpp
  src/clutter.cpp
  src/gl_backend.cpp
  src/image_io.cpp
  src/mt_sensor.cpp
  src/renderer.cpp
  src/scene_mesh.cpp
  src/scene_state.cpp
  src/shaders.cpp
  src/texture_field.cpp
  src/vtk_export.cpp)
add_library(billetmark::render ALIAS billetmark_render)
target_include_directories(billetmark_render PUBLIC include PRIVATE src)
target_link_libraries(billetmark_render
  PUBLIC billetmark::sim Eigen3::Eigen
  PRIVATE PkgConfig::OSMESA ${VTK_LIBRARIES} opencv_core opencv_imgcodecs)
billetmark_warnings(billetmark_render)
# The sensor loops are simple enough for the vectorizer.
set_source_files_properties(src/renderer.cpp PROPERTIES COMPILE_OPTIONS "-O3")
# The MT sensor model: one loop per frame over every pixel, built for the vectorizer (sqrt without
# errno, no FMA contraction so that the AVX2 and baseline builds agree bit for bit).
set_source_files_properties(src/mt_sensor.cpp PROPERTIES COMPILE_OPTIONS "-O3;-fno-math-errno;-ffp-contract=off")

cmake_minimum_required(VERSION 3.22)
project(billetmark VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(BILLETMARK_BUILD_TESTS "Build the GoogleTest suites" ON)
option(BILLETMARK_BUILD_BENCH "Build the Google Benchmark executables" ON)
option(BILLETMARK_SANITIZE "Build with address and undefined-behaviour sanitizers" OFF)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
endif()

include(cmake/Warnings.cmake)
if(BILLETMARK_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
  # Eigen stops trusting malloc's alignment under ASan and switches to its own aligned
  # allocator, while Debian's PCL (built without ASan) frees with plain free(): keep both on
  # glibc's 16-byte aligned malloc, as PCL was built.
  add_compile_definitions(EIGEN_MALLOC_ALREADY_ALIGNED=1)
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
# Debian's VTK (pulled in by PCL) names MPI::MPI_C in its link interface.
find_package(MPI COMPONENTS C QUIET)
find_package(PCL 1.10 REQUIRED COMPONENTS common io filters features search segmentation sample_consensus)
find_package(CLI11 REQUIRED CONFIG)
find_package(nlohmann_json 3 REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs features2d)
find_package(PkgConfig REQUIRED)
# Bullet in double precision (Debian's bullet-float64 defines BT_USE_DOUBLE_PRECISION).
pkg_check_modules(BULLET REQUIRED IMPORTED_TARGET bullet-float64)
pkg_check_modules(OSMESA REQUIRED IMPORTED_TARGET osmesa)

add_subdirectory(pipeline)
add_subdirectory(sim)
add_subdirectory(render)
add_subdirectory(hal)
add_subdirectory(scenarios)
add_subdirectory(app)

if(BILLETMARK_BUILD_TESTS OR BILLETMARK_BUILD_BENCH)
  # Procedural MT frames and descriptor pairs, shared by tests and benchmarks.
  add_subdirectory(tests/support)
endif()
if(BILLETMARK_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
if(BILLETMARK_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()

# Google Benchmark executables, opt-in (BILLETMARK_BUILD_BENCH). Each prints parseable figures.
add_executable(bench_face_extraction bench_face_extraction.cpp)
target_include_directories(bench_face_extraction PRIVATE ${PROJECT_SOURCE_DIR}/tests/pipeline)
target_link_libraries(bench_face_extraction PRIVATE
  billetmark::pipeline billetmark::sim benchmark::benchmark)
billetmark_warnings(bench_face_extraction)

# The twin's physics: Bullet step time on the roller table and a 14 m billet's whole pass.
add_executable(bench_twin bench_twin.cpp)
target_link_libraries(bench_twin PRIVATE billetmark::sim benchmark::benchmark)
billetmark_warnings(bench_twin)

# 2D detection per frame and the descriptor match in its window, beside their baselines.
add_executable(bench_detection bench_detection.cpp)
target_link_libraries(bench_detection PRIVATE
  billetmark::pipeline billetmark_test_support benchmark::benchmark)
billetmark_warnings(bench_detection)

# The twin's sensors (render/): a full-resolution 2D MT frame and 3D frame, wall time.
add_executable(bench_render bench_render.cpp)
target_include_directories(bench_render PRIVATE ${PROJECT_SOURCE_DIR}/tests/render)
target_link_libraries(bench_render PRIVATE billetmark::render benchmark::benchmark)
billetmark_warnings(bench_render)

# Raw bytes of a fixed set of frames, for before/after comparisons of renderer changes.
add_executable(render_dump render_dump.cpp)
target_include_directories(render_dump PRIVATE ${PROJECT_SOURCE_DIR}/tests/render)
target_link_libraries(render_dump PRIVATE billetmark::render)
billetmark_warnings(render_dump)

# One default trial end to end (twin, sensors, controller, pipeline), wall and process CPU.
add_executable(bench_trial bench_trial.cpp)
target_link_libraries(bench_trial PRIVATE billetmark_trial billetmark_process_pool billetmark::scenarios benchmark::benchmark)
target_compile_definitions(bench_trial PRIVATE BILLETMARK_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
billetmark_warnings(bench_trial)

# The bound on the pose refresh's tracking, from the twin's truth: the billet's motion between a
# 3D frame and the chalk, held or extrapolated (not a benchmark: a table on stdout).
add_executable(refresh_bound refresh_bound.cpp)
target_link_libraries(refresh_bound PRIVATE billetmark_trial billetmark::scenarios)
billetmark_warnings(refresh_bound)

include(GoogleTest)

# One ctest per GoogleTest case by default, so that ctest reports and reruns each case. Under the
# sanitizers every process pays for loading the instrumented libraries and for the leak check at
# exit, more than most cases take: there one ctest runs a whole executable (its cases in one
# process; GTEST_FILTER in the environment selects among them), listed by
# BILLETMARK_TEST_SHARDS in as many processes as it names.
option(BILLETMARK_TEST_PER_EXECUTABLE "One ctest per test executable instead of per case" OFF)
# name=N pairs: executables split over N ctest processes (gtest's own sharding).
set(BILLETMARK_TEST_SHARDS "test_trial=2;test_session=2" CACHE STRING
    "Test executables split over several processes when BILLETMARK_TEST_PER_EXECUTABLE is on")

function(billetmark_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE GTest::gtest_main GTest::gmock)
  target_compile_definitions(${name} PRIVATE
    BILLETMARK_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")
  if(NOT BILLETMARK_TEST_PER_EXECUTABLE)
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
    return()
  endif()
  set(shards 1)
  foreach(entry IN LISTS BILLETMARK_TEST_SHARDS)
    if(entry MATCHES "^${name}=([0-9]+)$")
      set(shards ${CMAKE_MATCH_1})
    endif()
  endforeach()
  if(shards LESS 1)
    message(FATAL_ERROR "BILLETMARK_TEST_SHARDS: ${name} needs at least 1 shard")
  endif()
  # A process that runs no case (a filter or a shard that selects none) fails: nothing passes
  # unseen.
  if(shards EQUAL 1)
    add_test(NAME ${name} COMMAND ${name})
    set_tests_properties(${name} PROPERTIES FAIL_REGULAR_EXPRESSION "Running 0 tests")
    return()
  endif()
  math(EXPR last "${shards} - 1")
  foreach(i RANGE ${last})
    add_test(NAME ${name}_shard${i} COMMAND ${name})
    set_tests_properties(${name}_shard${i} PROPERTIES
      ENVIRONMENT "GTEST_TOTAL_SHARDS=${shards};GTEST_SHARD_INDEX=${i}"
      FAIL_REGULAR_EXPRESSION "Running 0 tests")
  endforeach()
endfunction()

billetmark_test(test_detection pipeline/test_detection.cpp)
target_link_libraries(test_detection PRIVATE billetmark::pipeline billetmark_test_support)

billetmark_test(test_descriptor pipeline/test_descriptor.cpp pipeline/test_fusion.cpp)
target_link_libraries(test_descriptor PRIVATE billetmark::pipeline billetmark_test_support)

billetmark_test(test_calibration pipeline/test_calibration.cpp pipeline/test_marks.cpp)
target_link_libraries(test_calibration PRIVATE billetmark::pipeline)

billetmark_test(test_projection pipeline/test_projection.cpp pipeline/test_mt_section.cpp)
target_link_libraries(test_projection PRIVATE billetmark::pipeline)

billetmark_test(test_point_cloud pipeline/test_point_cloud.cpp)
target_link_libraries(test_point_cloud PRIVATE billetmark::pipeline)

billetmark_test(test_face_extraction pipeline/test_face_extraction.cpp)
target_link_libraries(test_face_extraction PRIVATE billetmark::pipeline billetmark::sim)

billetmark_test(test_analytic_cloud sim/test_analytic_cloud.cpp)
target_link_libraries(test_analytic_cloud PRIVATE billetmark::sim)

billetmark_test(test_scenarios_files scenarios/test_config_files.cpp)
target_link_libraries(test_scenarios_files PRIVATE billetmark::scenarios)

# End to end: the CLI as a user runs it.
add_test(NAME cli_end_to_end
  COMMAND ${CMAKE_COMMAND} -E env BILLETMARK=$<TARGET_FILE:billetmark>
          MAKE_MT_FRAMES=$<TARGET_FILE:make_mt_frames>
          bash ${CMAKE_CURRENT_SOURCE_DIR}/app/cli_end_to_end.sh ${CMAKE_CURRENT_SOURCE_DIR}/data
          ${CMAKE_CURRENT_BINARY_DIR}/cli_work)

# sweep on one machine and over two shards, merged: the same tables (eight short trials).
add_test(NAME scenario_sweep_shards
  COMMAND ${CMAKE_COMMAND} -E env BILLETMARK=$<TARGET_FILE:billetmark>
          bash ${CMAKE_CURRENT_SOURCE_DIR}/app/sweep_shards.sh ${PROJECT_SOURCE_DIR}/scenarios
          ${CMAKE_CURRENT_BINARY_DIR}/sweep_work)
set_tests_properties(scenario_sweep_shards PROPERTIES LABELS scenario TIMEOUT 900)

# Suites of the twin and of its sensors live beside their sources' folders.
include(sim/tests.cmake OPTIONAL)
include(render/tests.cmake OPTIONAL)

billetmark_test(test_line line/test_line.cpp)
target_link_libraries(test_line PRIVATE billetmark::line)

billetmark_test(test_trial app/test_trial.cpp)
target_link_libraries(test_trial PRIVATE billetmark_trial billetmark::scenarios)
target_compile_definitions(test_trial PRIVATE BILLETMARK_SCENARIO_DIR="${PROJECT_SOURCE_DIR}/scenarios")

billetmark_test(test_process_pool app/test_process_pool.cpp)
target_link_libraries(test_process_pool PRIVATE billetmark_process_pool)

billetmark_test(test_session app/test_session.cpp)
target_link_libraries(test_session PRIVATE billetmark_trial billetmark::scenarios)
target_compile_definitions(test_session PRIVATE BILLETMARK_SCENARIO_DIR="${PROJECT_SOURCE_DIR}/scenarios")

billetmark_test(test_reloc_rendered app/test_reloc_rendered.cpp)
target_link_libraries(test_reloc_rendered PRIVATE billetmark_trial billetmark::scenarios)
target_compile_definitions(test_reloc_rendered PRIVATE BILLETMARK_SCENARIO_DIR="${PROJECT_SOURCE_DIR}/scenarios")

billetmark_test(test_registry hal/test_registry.cpp)
target_link_libraries(test_registry PRIVATE billetmark::hal_sim billetmark::scenarios)

billetmark_test(test_sim_line hal/test_sim_line.cpp)
target_link_libraries(test_sim_line PRIVATE billetmark::hal_sim)

billetmark_test(test_plant_backends hal/test_plant_backends.cpp)
target_link_libraries(test_plant_backends PRIVATE billetmark::hal_sim billetmark_trial billetmark::scenarios PkgConfig::MODBUS)
target_compile_definitions(test_plant_backends PRIVATE BILLETMARK_SCENARIO_DIR="${PROJECT_SOURCE_DIR}/scenarios"
                                                   BILLETMARK_CLI="$<TARGET_FILE:billetmark>")
add_dependencies(test_plant_backends billetmark)

billetmark_test(test_scenario scenarios/test_scenario.cpp)
target_link_libraries(test_scenario PRIVATE billetmark::scenarios)
target_compile_definitions(test_scenario PRIVATE BILLETMARK_SCENARIO_DIR="${PROJECT_SOURCE_DIR}/scenarios")

# The scenario suite: each shipped scenario run end to end in the twin, its expect: bounds
# checked (`billetmark run` exits 3 when one is broken and says which).
foreach(s nominal nominal_none vibration_low vibration_medium vibration_high rotation
          lateral_drift lighting_change fast_line_1ms fast_line_2ms sensor_dropout back_to_back
          two_flaws rotation_10deg rotation_10deg_refresh nominal_refresh bowed bowed_none billet_ends
          wheel_slip wheel_slip_unscaled wheel_slip_varying)
  add_test(NAME scenario_${s}
    COMMAND $<TARGET_FILE:billetmark> run --scenario ${PROJECT_SOURCE_DIR}/scenarios/${s}.yaml
            --out ${CMAKE_CURRENT_BINARY_DIR}/scenario_runs/${s})
  set_tests_properties(scenario_${s} PROPERTIES LABELS scenario TIMEOUT 600)
endforeach()

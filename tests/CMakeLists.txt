find_package(GTest REQUIRED)
include(GoogleTest)

# The unit tests are one executable that links the library exactly as a user would, compiled as
# two unity batches (one per core of the CI machine): a batch parses the headers once and
# instantiates each problem's solver, verifier and closed loop once, where one executable per
# file did both in every file. The groups are balanced by their files' compile times.
set(XTFC_UNIT_TEST_GROUPS
  "problems_test solver_test whitening_test simulation_test c_export_test lqr_test hjb_residual_test sampling_test activation_test"
  "rollout_test verification_test trajectory_optimization_test training_region_test parameters_test policy_test model_io_test value_model_test control_test spline_test")
set(unit_sources)
set(group_index 0)
foreach(group IN LISTS XTFC_UNIT_TEST_GROUPS)
  separate_arguments(names UNIX_COMMAND "${group}")
  foreach(name IN LISTS names)
    list(APPEND unit_sources ${name}.cc)
    set_source_files_properties(${name}.cc PROPERTIES UNITY_GROUP unit_${group_index})
  endforeach()
  math(EXPR group_index "${group_index} + 1")
endforeach()
add_executable(unit_tests ${unit_sources})
set_target_properties(unit_tests PROPERTIES UNITY_BUILD ON UNITY_BUILD_MODE GROUP)
target_link_libraries(unit_tests PRIVATE xtfc::xtfc xtfc::cli GTest::gtest GTest::gtest_main
  nlohmann_json::nlohmann_json ${CMAKE_DL_LIBS})
target_include_directories(unit_tests PRIVATE ${PROJECT_SOURCE_DIR})
# The exported C is compiled by the C compiler a user would use.
find_program(XTFC_C_COMPILER NAMES cc gcc REQUIRED)
target_compile_definitions(unit_tests PRIVATE XTFC_C_COMPILER="${XTFC_C_COMPILER}")
gtest_discover_tests(unit_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)

if(XTFC_BUILD_DRIVERS)
  add_executable(driver_test driver_test.cc)
  target_link_libraries(driver_test PRIVATE xtfc::xtfc GTest::gtest GTest::gtest_main
    nlohmann_json::nlohmann_json)
  target_include_directories(driver_test PRIVATE ${PROJECT_SOURCE_DIR})
  target_compile_definitions(driver_test PRIVATE
    XTFC_DOUBLE_INTEGRATOR="$<TARGET_FILE:xtfc_double_integrator>"
    XTFC_NONLINEAR="$<TARGET_FILE:xtfc_nonlinear>"
    XTFC_PENDULUM="$<TARGET_FILE:xtfc_pendulum>"
    XTFC_DETUMBLING="$<TARGET_FILE:xtfc_detumbling>"
    XTFC_ATTITUDE="$<TARGET_FILE:xtfc_attitude>"
    XTFC_EXACT6="$<TARGET_FILE:xtfc_exact6>"
    XTFC_CHAIN="$<TARGET_FILE:xtfc_chain>"
    XTFC_EVAL="$<TARGET_FILE:xtfc_eval>"
    XTFC_VERIFY="$<TARGET_FILE:xtfc_verify>"
    XTFC_EXPORT="$<TARGET_FILE:xtfc_export>"
    XTFC_BENCH="$<TARGET_FILE:xtfc_bench>")
  add_dependencies(driver_test xtfc_double_integrator xtfc_nonlinear xtfc_pendulum
    xtfc_detumbling xtfc_attitude xtfc_exact6 xtfc_chain xtfc_eval xtfc_verify xtfc_export
    xtfc_bench)
  gtest_discover_tests(driver_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endif()

# Install to a temporary prefix, then configure, build and run an outside project against it.
# (Not in a sanitizer build: the outside project is built as a user would, without the
# sanitizers that the installed library would then need.)
if(NOT XTFC_SANITIZE)
add_test(NAME install_test
  COMMAND ${CMAKE_COMMAND}
    -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
    -DBINARY_DIR=${PROJECT_BINARY_DIR}
    -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/install_test
    -DBUILD_TYPE=${CMAKE_BUILD_TYPE}
    "-DLAPACK_LIBRARIES=${LAPACK_LIBRARIES}"
    -DCC=${XTFC_C_COMPILER}
    -P ${CMAKE_CURRENT_SOURCE_DIR}/install_test/run.cmake)
set_tests_properties(install_test PROPERTIES TIMEOUT 900)
endif()

# The figures: a driver's output through tools/plot.py (Debian's python3 with matplotlib).
if(XTFC_BUILD_DRIVERS)
  add_test(NAME plot_test
    COMMAND ${CMAKE_COMMAND}
      -DDRIVER=$<TARGET_FILE:xtfc_nonlinear>
      -DPYTHON=/usr/bin/python3
      -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
      -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/plot_test
      -P ${CMAKE_CURRENT_SOURCE_DIR}/plot_test.cmake)
endif()

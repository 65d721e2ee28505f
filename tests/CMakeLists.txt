find_package(GTest REQUIRED)
include(GoogleTest)

# Each unit's tests link the library exactly as a user would; the driver tests run the built
# executables.
function(xtfc_test name)
  add_executable(${name} ${name}.cc ${ARGN})
  target_link_libraries(${name} PRIVATE xtfc::xtfc GTest::gtest GTest::gtest_main)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

xtfc_test(activation_test)
xtfc_test(control_test)
xtfc_test(lqr_test)
xtfc_test(sampling_test)
xtfc_test(value_model_test)
xtfc_test(hjb_residual_test)
xtfc_test(problems_test)
xtfc_test(solver_test)
xtfc_test(whitening_test)
xtfc_test(simulation_test)
xtfc_test(model_io_test)
xtfc_test(trajectory_optimization_test)
xtfc_test(verification_test)
xtfc_test(training_region_test)
xtfc_test(policy_test)
xtfc_test(rollout_test)
xtfc_test(parameters_test)
target_link_libraries(parameters_test PRIVATE xtfc::cli)
# The exported C is compiled by the C compiler a user would use.
find_program(XTFC_C_COMPILER NAMES cc gcc REQUIRED)
xtfc_test(c_export_test)
target_compile_definitions(c_export_test PRIVATE XTFC_C_COMPILER="${XTFC_C_COMPILER}")
target_link_libraries(c_export_test PRIVATE ${CMAKE_DL_LIBS})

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

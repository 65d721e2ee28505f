# Installs xtfc to a temporary prefix, then configures, builds and runs an outside project that
# uses it through find_package(xtfc), as a user would.
file(REMOVE_RECURSE ${WORK_DIR})
function(run)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE code)
  if(NOT code EQUAL 0)
    message(FATAL_ERROR "failed (${code}): ${ARGN}")
  endif()
endfunction()
# Runs a command that must exit with `expected` and print `message` on stderr.
function(run_fails expected message)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE code ERROR_VARIABLE err OUTPUT_QUIET)
  string(FIND "${err}" "${message}" at)
  if(NOT code EQUAL expected OR at EQUAL -1)
    message(FATAL_ERROR "expected exit ${expected} and '${message}', got ${code}: ${err}")
  endif()
endfunction()
function(expect_file path)
  if(NOT EXISTS ${path})
    message(FATAL_ERROR "missing ${path}")
  endif()
endfunction()
run(${CMAKE_COMMAND} --install ${BINARY_DIR} --prefix ${WORK_DIR}/prefix)
run(${CMAKE_COMMAND} -S ${SOURCE_DIR}/tests/install_test/project -B ${WORK_DIR}/build
    -DCMAKE_PREFIX_PATH=${WORK_DIR}/prefix -DCMAKE_BUILD_TYPE=${BUILD_TYPE})
run(${CMAKE_COMMAND} --build ${WORK_DIR}/build -j2)
run(${WORK_DIR}/build/oscillator)

# The user's driver, xtfc::cli::Main: solve with outputs, a saved model, then that model
# evaluated and verified, and bad input refused.
set(driver ${WORK_DIR}/build/oscillator_driver)
run(${driver} --output_dir=${WORK_DIR}/run --save_model=${WORK_DIR}/run/model.json
    --mc_trajectories=2 --verify_starts=4)
foreach(file summary.json loss_history.csv value_grid.csv trajectories.csv verification.csv
        model.json)
  expect_file(${WORK_DIR}/run/${file})
endforeach()
file(WRITE ${WORK_DIR}/states.csv "x1,x2\n0.5,-0.25\n0,0\n")
run(${driver} --model=${WORK_DIR}/run/model.json --points=${WORK_DIR}/states.csv
    --out=${WORK_DIR}/values.csv)
file(READ ${WORK_DIR}/values.csv values)
string(FIND "${values}" "x1,x2,V,dV_dx1,dV_dx2,u1\n0.5,-0.25,0.3125" at)
if(at EQUAL -1)
  message(FATAL_ERROR "unexpected evaluation: ${values}")
endif()
run(${driver} --model=${WORK_DIR}/run/model.json --verify_starts=4
    --output_dir=${WORK_DIR}/verified)
expect_file(${WORK_DIR}/verified/verification.csv)
expect_file(${WORK_DIR}/verified/verification.json)
run_fails(1 "error: --mass: unknown flag" ${driver} --mass=2)
run_fails(1 "--model: give --points, --verify_starts or --export_c" ${driver}
          --model=${WORK_DIR}/run/model.json)
file(READ ${WORK_DIR}/run/model.json saved)
string(REPLACE "\"oscillator\"" "\"pendulum\"" saved "${saved}")
file(WRITE ${WORK_DIR}/other.json "${saved}")
run_fails(1 "--model: a model of the pendulum problem, not of oscillator" ${driver}
          --model=${WORK_DIR}/other.json --points=${WORK_DIR}/states.csv)

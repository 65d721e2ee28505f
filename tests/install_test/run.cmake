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

# xtfc imposes no linker option: with the linker's defaults every BLAS/LAPACK symbol of the
# user's program (its own, Ceres', SuiteSparse's) binds to LAPACK::LAPACK's library, not to the
# ATLAS BLAS that Debian's Ceres also names.
list(GET LAPACK_LIBRARIES 0 lapack)
get_filename_component(lapack ${lapack} NAME_WE)
execute_process(COMMAND ${CMAKE_COMMAND} -E env LD_BIND_NOW=1 LD_DEBUG=bindings
                        ${WORK_DIR}/build/oscillator_driver --help
                RESULT_VARIABLE code OUTPUT_QUIET ERROR_VARIABLE bindings)
string(REGEX MATCHALL "binding file [^\n]* to [^ ]* \\[[0-9]+\\]: normal symbol `d(gemm|geqrf|potrf|gees|syrk)_'"
       blas "${bindings}")
list(LENGTH blas count)
if(NOT code EQUAL 0 OR count EQUAL 0)
  message(FATAL_ERROR "no BLAS/LAPACK bindings seen (exit ${code})")
endif()
foreach(line IN LISTS blas)
  string(REGEX REPLACE "^.* to ([^ ]*) .*$" "\\1" target "${line}")
  get_filename_component(target ${target} NAME_WE)
  if(NOT target STREQUAL lapack)
    message(FATAL_ERROR "a BLAS/LAPACK symbol binds to ${target}, not ${lapack}: ${line}")
  endif()
endforeach()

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
# Its closed loop from a start of the user's, as the driver simulated it after the solve.
run(${driver} --model=${WORK_DIR}/run/model.json --x0=0.5,-0.25 --mc_trajectories=0
    --output_dir=${WORK_DIR}/closed)
file(READ ${WORK_DIR}/closed/closed_loop.json closed)
string(FIND "${closed}" "\"trajectories\": 1," at)
if(at EQUAL -1)
  message(FATAL_ERROR "unexpected closed loop: ${closed}")
endif()
expect_file(${WORK_DIR}/closed/trajectories.csv)

# The model exported to C (B(x) is a hook here, the oscillator's gain depends on x1), compiled
# as strict C99 into the user's program: V and u as the driver evaluated them.
run(${driver} --model=${WORK_DIR}/run/model.json --export_c --output_dir=${WORK_DIR}/c)
run(${CC} -std=c99 -Wall -Wextra -Werror -pedantic -O2 -I${WORK_DIR}/c
    ${SOURCE_DIR}/tests/install_test/project/use_export.c ${WORK_DIR}/c/xtfc.c -lm
    -o ${WORK_DIR}/use_export)
execute_process(COMMAND ${WORK_DIR}/use_export RESULT_VARIABLE code OUTPUT_VARIABLE exported)
if(NOT code EQUAL 0 OR NOT exported MATCHES "^V=0.3125 u=0.3125 Vf=0.3125 uf=0.3125 outside=0")
  message(FATAL_ERROR "unexpected exported controller (${code}): ${exported}")
endif()
run_fails(1 "error: --mass: unknown flag" ${driver} --mass=2)
run_fails(1 "--model: give --points, --verify_starts, --x0 (the closed loop) or --export_c" ${driver}
          --model=${WORK_DIR}/run/model.json)
file(READ ${WORK_DIR}/run/model.json saved)
string(REPLACE "\"oscillator\"" "\"pendulum\"" saved "${saved}")
file(WRITE ${WORK_DIR}/other.json "${saved}")
run_fails(1 "--model: a model of the pendulum problem, not of oscillator" ${driver}
          --model=${WORK_DIR}/other.json --points=${WORK_DIR}/states.csv)

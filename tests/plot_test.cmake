# Runs a driver, then tools/plot.py on its output directory, and checks the figures exist.
file(REMOVE_RECURSE ${WORK_DIR})
# loss.png plots Ceres iterations, so Ceres must have work: without policy iteration, which would
# meet the tolerance first, and with the gradient constraint, since the default Hessian one
# makes Problem 2's quadratic value exact with beta = 0.
execute_process(COMMAND ${DRIVER} --mc_trajectories=5 --policy_iterations=0
                        --origin_constraint=value_and_gradient --output_dir=${WORK_DIR} OUTPUT_QUIET
                RESULT_VARIABLE code)
if(NOT code EQUAL 0)
  message(FATAL_ERROR "driver failed (${code})")
endif()
execute_process(COMMAND ${PYTHON} ${SOURCE_DIR}/tools/plot.py ${WORK_DIR} RESULT_VARIABLE code)
if(NOT code EQUAL 0)
  message(FATAL_ERROR "plot.py failed (${code})")
endif()
foreach(figure value value_error residual loss trajectories phase)
  if(NOT EXISTS ${WORK_DIR}/${figure}.png)
    message(FATAL_ERROR "plot.py wrote no ${figure}.png")
  endif()
endforeach()
# loss_history.csv as drivers before iteration_seconds and linear_solver_iterations wrote it.
file(READ ${WORK_DIR}/loss_history.csv history)
string(REGEX REPLACE "([^,\n]*,[^,\n]*,[^,\n]*,[^,\n]*),[^,\n]*,[^,\n]*" "\\1" old_history
       "${history}")
if(NOT old_history MATCHES "^iteration,cost,gradient_norm,seconds\n")
  message(FATAL_ERROR "could not make the old loss_history.csv: '${old_history}'")
endif()
file(WRITE ${WORK_DIR}/loss_history.csv "${old_history}")
file(REMOVE ${WORK_DIR}/loss.png)
execute_process(COMMAND ${PYTHON} ${SOURCE_DIR}/tools/plot.py ${WORK_DIR} RESULT_VARIABLE code)
if(NOT code EQUAL 0 OR NOT EXISTS ${WORK_DIR}/loss.png)
  message(FATAL_ERROR "plot.py on an old loss_history.csv: exit ${code}")
endif()
execute_process(COMMAND ${PYTHON} ${SOURCE_DIR}/tools/plot.py ${WORK_DIR}/missing
                RESULT_VARIABLE code ERROR_VARIABLE err)
if(code EQUAL 0 OR NOT err MATCHES "^error: ")
  message(FATAL_ERROR "plot.py on a missing directory: exit ${code}, '${err}'")
endif()

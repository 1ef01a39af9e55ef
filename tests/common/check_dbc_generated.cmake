# ctest helper: regenerate the DBC into OUT and compare it with the committed DBC.
execute_process(COMMAND ${PYTHON} ${GEN} ${OUT} RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "gen_dbc.py failed (${rc})")
endif()
execute_process(COMMAND ${CMAKE_COMMAND} -E compare_files ${DBC} ${OUT} RESULT_VARIABLE diff)
if(NOT diff EQUAL 0)
  message(FATAL_ERROR "${DBC} differs from what common/tools/gen_dbc.py writes: rerun it")
endif()

# LancioHil.cmake — register HIL tests: ctest tests that run inside hil/with-vcan (a vcan bus: the host's, a
# private network namespace, or a user-mode Linux guest; see `hil/with-vcan --help`).
#
#   include(${PROJECT_SOURCE_DIR}/cmake/LancioHil.cmake)
#
#   lancio_add_hil_test(NAME <name> COMMAND <cmd> [args...]
#                       [TIMEOUT <seconds>]            # default LANCIO_HIL_TIMEOUT (300)
#                       [INTERFACES <if> [<if>...]]     # default vcan0; the first is $LANCIO_CAN, the rest
#                                                       # $LANCIO_CAN_EXTRA
#                       [LABELS <label>...]             # added to the label `hil`
#                       [ENVIRONMENT <VAR=value>...]    # passed to the test (and into the guest)
#                       [WORKING_DIRECTORY <dir>])
#
# <cmd> may be a target name (as with add_test) or any program / $<TARGET_FILE:...> expression.
# The test gets label `hil`, ctest TIMEOUT = <seconds> + 30, and LANCIO_VCAN_TIMEOUT = <seconds>, so that
# with-vcan's own timeout fires first, kills the guest and the command, cleans up and exits 124.
# with-vcan exits 125 when it cannot make a bus at all (and says why), which fails the test.
# Run them with `ctest -L hil`, skip them with `ctest -LE hil`.
include_guard(GLOBAL)

set(LANCIO_WITH_VCAN "${CMAKE_CURRENT_LIST_DIR}/../hil/with-vcan")
cmake_path(NORMAL_PATH LANCIO_WITH_VCAN)
set(LANCIO_WITH_VCAN "${LANCIO_WITH_VCAN}" CACHE INTERNAL "hil/with-vcan, the runner of every HIL test")
set(LANCIO_HIL_TIMEOUT 300 CACHE STRING "Default timeout (s) of a HIL test inside with-vcan")

# When the bus is the host's own vcan0 (it existed at configure time), HIL tests share it: run them one at a
# time. In a private namespace or a user-mode Linux guest each test has its own bus and they run in parallel.
if(EXISTS /sys/class/net/vcan0)
  set(_lancio_hil_shared_default ON)
else()
  set(_lancio_hil_shared_default OFF)
endif()
option(LANCIO_HIL_SHARED_BUS "HIL tests share one host vcan: serialise them (RESOURCE_LOCK)" ${_lancio_hil_shared_default})

function(lancio_add_hil_test)
  cmake_parse_arguments(PARSE_ARGV 0 arg "" "NAME;TIMEOUT;WORKING_DIRECTORY"
                        "COMMAND;INTERFACES;LABELS;ENVIRONMENT")
  if(arg_UNPARSED_ARGUMENTS)
    message(FATAL_ERROR "lancio_add_hil_test: unknown arguments ${arg_UNPARSED_ARGUMENTS}")
  endif()
  if(NOT arg_NAME)
    message(FATAL_ERROR "lancio_add_hil_test: NAME is required")
  endif()
  if(NOT arg_COMMAND)
    message(FATAL_ERROR "lancio_add_hil_test(${arg_NAME}): COMMAND is required")
  endif()
  if(NOT arg_TIMEOUT)
    set(arg_TIMEOUT ${LANCIO_HIL_TIMEOUT})
  endif()
  if(NOT arg_TIMEOUT MATCHES "^[0-9]+$" OR arg_TIMEOUT EQUAL 0)
    message(FATAL_ERROR "lancio_add_hil_test(${arg_NAME}): TIMEOUT must be a positive number of seconds")
  endif()

  # add_test resolves a target name only in the first word, which is with-vcan here: do it ourselves.
  list(POP_FRONT arg_COMMAND _cmd)
  if(TARGET "${_cmd}")
    set(_cmd "$<TARGET_FILE:${_cmd}>")
  endif()

  # In a user-mode Linux guest the command's stdout is a console (a tty): keep gtest's colour codes out of logs.
  set(_env "LANCIO_VCAN_TIMEOUT=${arg_TIMEOUT}" "GTEST_COLOR=no")
  if(arg_INTERFACES)
    list(POP_FRONT arg_INTERFACES _can)
    list(APPEND _env "LANCIO_CAN=${_can}")
    if(arg_INTERFACES)
      list(JOIN arg_INTERFACES " " _extra)
      list(APPEND _env "LANCIO_CAN_EXTRA=${_extra}")
    endif()
  endif()
  list(APPEND _env ${arg_ENVIRONMENT})

  if(arg_WORKING_DIRECTORY)
    set(_wd WORKING_DIRECTORY "${arg_WORKING_DIRECTORY}")
  else()
    set(_wd "")
  endif()
  add_test(NAME "${arg_NAME}" COMMAND "${LANCIO_WITH_VCAN}" "${_cmd}" ${arg_COMMAND} ${_wd})

  math(EXPR _ctest_timeout "${arg_TIMEOUT} + 30")
  set(_labels hil ${arg_LABELS})
  set_tests_properties("${arg_NAME}" PROPERTIES
    LABELS "${_labels}"
    TIMEOUT ${_ctest_timeout}
    ENVIRONMENT "${_env}")
  if(LANCIO_HIL_SHARED_BUS)
    set_property(TEST "${arg_NAME}" APPEND PROPERTY RESOURCE_LOCK lancio_host_vcan)
  endif()
endfunction()

# lancio babble: unit tests of the trial generator and of the telemetry -> Trial assembly
# (label host), and HIL tests of `lancio babble` against lancio-rt + lancio-sim under one hil/with-vcan (label hil,
# also babble_hil): a 6-trial session; kill -9, SIGINT and --resume.
add_executable(babble_test generator_test.cpp assembler_test.cpp)
target_link_libraries(babble_test PRIVATE lancio::babble lancio::host_planio GTest::gtest_main)
gtest_discover_tests(babble_test TEST_PREFIX "babble." PROPERTIES LABELS host)

if(TARGET lancio-rt AND TARGET lancio AND TARGET lancio-sim)
  include(${PROJECT_SOURCE_DIR}/cmake/LancioHil.cmake)
  find_program(LANCIO_BABBLE_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
  find_program(LANCIO_BABBLE_PYTHON NAMES python3)
  if(NOT LANCIO_BABBLE_PYTHON)
    message(STATUS "tests/babble: no python3: the babble HIL tests are not registered")
    return()
  endif()
  set(_args $<TARGET_FILE:lancio-sim> $<TARGET_FILE:lancio-rt> $<TARGET_FILE:lancio> ${LANCIO_BABBLE_PYTHON})
  lancio_add_hil_test(NAME babble_hil_session TIMEOUT 90 LABELS babble_hil
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/babble.sh ${_args})
  lancio_add_hil_test(NAME babble_hil_resume TIMEOUT 90 LABELS babble_hil
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/resume.sh ${_args})
endif()

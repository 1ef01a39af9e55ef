# lancio babble: unit tests of the trial generator, of the telemetry -> Trial assembly and of --stacks' merge
# and coordinator (label host), and HIL tests of `lancio babble` against lancio-rt + lancio-sim under one hil/with-vcan (label hil,
# also babble_hil): a 6-trial session; kill -9, SIGINT and --resume.
add_executable(babble_test generator_test.cpp assembler_test.cpp)
target_link_libraries(babble_test PRIVATE lancio::babble lancio::host_planio GTest::gtest_main)
gtest_discover_tests(babble_test TEST_PREFIX "babble." PROPERTIES LABELS host)

# --stacks without a bus: the merge, the part-file follower, and the coordinator with stand-in stacks.
find_package(nlohmann_json 3 REQUIRED)
add_executable(babble_fake_stack fake_stack.cpp)
target_link_libraries(babble_fake_stack PRIVATE lancio::babble nlohmann_json::nlohmann_json)
add_executable(babble_stacks_test stacks_test.cpp)
target_link_libraries(babble_stacks_test PRIVATE lancio::babble nlohmann_json::nlohmann_json GTest::gtest_main)
target_compile_definitions(babble_stacks_test PRIVATE LANCIO_FAKE_STACK="$<TARGET_FILE:babble_fake_stack>")
add_dependencies(babble_stacks_test babble_fake_stack)
gtest_discover_tests(babble_stacks_test TEST_PREFIX "babble_stacks." PROPERTIES LABELS host)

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
  # --stacks 2 equals one stack, byte for byte: it starts its own hil/with-vcan runs (a guest per stack).
  add_test(NAME babble_hil_stacks COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/stacks.sh $<TARGET_FILE:lancio-sim>
    $<TARGET_FILE:lancio-rt> $<TARGET_FILE:lancio> ${LANCIO_WITH_VCAN} ${LANCIO_BABBLE_PYTHON})
  set_tests_properties(babble_hil_stacks PROPERTIES LABELS "hil;babble_hil" TIMEOUT 150
    ENVIRONMENT "LANCIO_VCAN_TIMEOUT=120")
  if(LANCIO_HIL_SHARED_BUS)
    set_property(TEST babble_hil_stacks APPEND PROPERTY RESOURCE_LOCK lancio_host_vcan)
  endif()
endif()

# Unit tests of lancio::common: protocol (units, golden frames, round trips, decode errors, random frames),
# candump log lines, and the DBC checked against the C++ definitions.
add_executable(common_test
  protocol_test.cpp
  candump_log_test.cpp
  dbc_test.cpp
  plan_test.cpp
  model_test.cpp
  alloc_counter.cpp)
target_link_libraries(common_test PRIVATE lancio::common GTest::gtest_main)
# The DBC under test: the one in the source tree (set by common/CMakeLists.txt).
target_compile_definitions(common_test PRIVATE LANCIO_DBC_FILE="${LANCIO_DBC_FILE}")
# Prefixed so that `ctest -R common` selects exactly these.
gtest_discover_tests(common_test TEST_PREFIX "common." PROPERTIES LABELS common)

# The committed DBC is what common/tools/gen_dbc.py writes (so nobody hand-edits one board and not the others).
find_package(Python3 COMPONENTS Interpreter QUIET)
if(Python3_Interpreter_FOUND)
  cmake_path(GET LANCIO_DBC_FILE PARENT_PATH lancio_common_dir)
  add_test(NAME common.dbc_is_generated
           COMMAND ${CMAKE_COMMAND} -DPYTHON=${Python3_EXECUTABLE}
                   -DGEN=${lancio_common_dir}/tools/gen_dbc.py -DDBC=${LANCIO_DBC_FILE}
                   -DOUT=${CMAKE_CURRENT_BINARY_DIR}/lancio.generated.dbc
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/check_dbc_generated.cmake)
  set_tests_properties(common.dbc_is_generated PROPERTIES LABELS common)
endif()

# Own binary: it replaces operator new and malloc/calloc/realloc/free and defines eigen_assert +
# EIGEN_RUNTIME_NO_MALLOC, so it must not be linked with alloc_counter.cpp.
add_executable(inference_test inference_test.cpp)
target_link_libraries(inference_test PRIVATE lancio::common GTest::gtest_main)
gtest_discover_tests(inference_test TEST_PREFIX "common." PROPERTIES LABELS common)

# lancio::config: lancio-rt's TOML file, loaded and validated (the refusal table is shared with the planner's
# parity test, tests/planner/config_parity_test.cpp).
add_executable(config_test rt_config_file_test.cpp)
target_link_libraries(config_test PRIVATE lancio::config GTest::gtest_main)
target_compile_definitions(config_test PRIVATE
  LANCIO_EXAMPLE_CONFIG="${PROJECT_SOURCE_DIR}/firmware/app/lancio-rt.example.toml")
gtest_discover_tests(config_test TEST_PREFIX "common." PROPERTIES LABELS common)

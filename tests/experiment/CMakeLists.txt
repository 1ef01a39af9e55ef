# lancio experiment. Unit tests (label unit): targets CSV, the thesis's tables, report
# rendering, the SVG writer, the CAN-log analysis on synthetic logs.
add_executable(experiment_test targets_test.cpp report_test.cpp svg_test.cpp canlog_test.cpp)
target_link_libraries(experiment_test PRIVATE lancio::experiment lancio::throwing lancio::common GTest::gtest_main)
gtest_discover_tests(experiment_test TEST_PREFIX "experiment." PROPERTIES LABELS "unit;host")

# HIL (labels hil, experiment_hil): `lancio experiment reach` (SETUP and 02 x 50 steps) and `lancio experiment throw`
# (one floor target) with a tiny NARX made by the fixture below, each starting its own lancio-sim + lancio-rt on the
# bus hil/with-vcan provides; check.py asserts on the outputs and re-reads the CAN logs itself.
#   ctest --test-dir BUILD -L experiment_hil        LANCIO_EXPERIMENT_KEEP=1 keeps each case's files (printed)
if(TARGET lancio-rt AND TARGET lancio AND TARGET lancio-sim AND TARGET lancio-sim-babble)
  include(${PROJECT_SOURCE_DIR}/cmake/LancioHil.cmake)
  # Debian's python3 first: a pyenv shim costs seconds per start in the user-mode Linux guest.
  find_program(LANCIO_EXPERIMENT_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
  find_program(LANCIO_EXPERIMENT_PYTHON NAMES python3)
  if(NOT LANCIO_EXPERIMENT_PYTHON)
    message(STATUS "tests/experiment: no python3: the experiment HIL tests are not registered")
    return()
  endif()
  set(_dir ${CMAKE_CURRENT_SOURCE_DIR})
  set(_model ${CMAKE_CURRENT_BINARY_DIR}/model/narx.lncm)
  # The fixture: a 20-trial synthetic babble (no bus) and an 8-hidden-unit NARX, a few seconds, outside with-vcan.
  add_test(NAME experiment_hil_model
    COMMAND bash ${_dir}/make_model.sh $<TARGET_FILE:lancio-sim-babble> $<TARGET_FILE:lancio> ${CMAKE_CURRENT_BINARY_DIR}/model)
  set_tests_properties(experiment_hil_model PROPERTIES FIXTURES_SETUP experiment_model LABELS "hil;experiment_hil" TIMEOUT 120)
  lancio_add_hil_test(NAME experiment_hil_reach TIMEOUT 120 LABELS experiment_hil
    COMMAND bash ${_dir}/reach.sh $<TARGET_FILE:lancio> ${LANCIO_EXPERIMENT_PYTHON} ${_model})
  lancio_add_hil_test(NAME experiment_hil_throw TIMEOUT 120 LABELS experiment_hil
    COMMAND bash ${_dir}/throw.sh $<TARGET_FILE:lancio> ${LANCIO_EXPERIMENT_PYTHON} ${_model})
  lancio_add_hil_test(NAME experiment_hil_throw_primitive TIMEOUT 300 LABELS experiment_hil
    COMMAND bash ${_dir}/throw_primitive.sh $<TARGET_FILE:lancio> ${LANCIO_EXPERIMENT_PYTHON} ${_model})
  set_tests_properties(experiment_hil_reach experiment_hil_throw experiment_hil_throw_primitive PROPERTIES
    FIXTURES_REQUIRED experiment_model)
endif()

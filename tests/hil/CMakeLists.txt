# HIL tests: real CAN frames between the test (a bus master, lancio::hil_client) and lancio-sim, on vcan0.
# Every test is a ctest test with label `hil`, run through hil/with-vcan (its own bus, or its own UML guest).
# Run: ctest --test-dir build/default -L hil   (or: cmake --build build/default --target hil_tests first)
add_executable(hil_tests
  test_boards.cpp test_velocity.cpp test_limits.cpp test_torque.cpp test_hand.cpp test_lockstep.cpp
  test_calibration.cpp test_malformed.cpp)
target_link_libraries(hil_tests PRIVATE lancio::hil_client lancio::socketcan GTest::gtest_main)

# Lockstep speed and TICK round trip (figures for docs/performance.md; not a test).
add_executable(hil_bench hil_bench.cpp)
target_link_libraries(hil_bench PRIVATE lancio::hil_client lancio::socketcan)

add_dependencies(hil_tests lancio-sim)
add_dependencies(hil_bench lancio-sim)

# One ctest test per case, so that ctest -j runs them side by side (each in its own with-vcan bus); the cases
# inside one registration run one after the other in one process.
set(_cases
  boards     "HilBoards.*"       60
  velocity   "ArmJoints/HilVelocity.*" 120
  limits     "HilLimits.*"       120
  torque     "HilTorque.*"       120
  hand       "HilHand.*"         180
  lockstep   "HilLockstep.*"     120
  calibration "HilCalibration.*" 180
  malformed  "HilMalformed.*"    60)
while(_cases)
  list(POP_FRONT _cases _name _filter _timeout)
  lancio_add_hil_test(NAME hil.${_name} COMMAND $<TARGET_FILE:hil_tests> --gtest_filter=${_filter} TIMEOUT ${_timeout})
endwhile()

# The bus format held against can-utils (cansend, candump), which nobody here wrote.
lancio_add_hil_test(NAME hil.cansend_candump
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cansend_candump.sh $<TARGET_FILE:lancio-sim> TIMEOUT 120)

# Fault campaign (ctest label `faults`, also `hil`): each case injects one fault into lancio-sim / lancio-rt /
# the `lancio` CLI under hil/with-vcan and checks the outcome. Figures: docs/reliability.md.
#   ctest --test-dir build -L faults          LANCIO_RT_HIL_KEEP=1 keeps each case's files (printed)
include(${PROJECT_SOURCE_DIR}/cmake/LancioHil.cmake)
find_program(LANCIO_FAULTS_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
find_program(LANCIO_FAULTS_PYTHON NAMES python3)
if(NOT LANCIO_FAULTS_PYTHON)
  message(STATUS "tests/faults: no python3: the fault cases are not registered")
  return()
endif()
set(_args $<TARGET_FILE:lancio-sim> $<TARGET_FILE:lancio-rt> $<TARGET_FILE:lancio> ${LANCIO_FAULTS_PYTHON})
set(_dir ${CMAKE_CURRENT_SOURCE_DIR})

# kill -9 of `lancio babble` at random points, --resume each time: 20 trials, nothing lost, the same as uninterrupted.
lancio_add_hil_test(NAME faults_babble_kill9 TIMEOUT 240 LABELS faults COMMAND bash ${_dir}/babble_kill9.sh ${_args})
# A damaged dataset record: info exits 1 naming it, split/train/eval warn and use the rest, resume keeps every
# byte, repair moves it aside; 0 usable trials is an error.
lancio_add_hil_test(NAME faults_dataset_corrupt TIMEOUT 120 LABELS faults COMMAND bash ${_dir}/dataset_corrupt.sh ${_args})
# Delayed board replies in lockstep (--delay-ticks): discovery completes, a plan runs, its state N ticks late; a
# delay beyond the configuration timeout faults `configuration`; --delay-ms in lockstep is refused.
lancio_add_hil_test(NAME faults_sim_delay TIMEOUT 120 LABELS faults COMMAND bash ${_dir}/sim_delay.sh ${_args})

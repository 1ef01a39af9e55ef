# The fault campaign (docs/reliability.md): HIL cases that inject one fault each into lancio-sim / lancio-rt /
# the bus / the command server, check lancio-rt's reaction, and check that once the fault cleared `lancio reset`
# and a new plan run to the end. ctest label `faults` (and `hil`: each runs through hil/with-vcan, lockstep).
# Each script sources tests/rt_hil/common.sh and tests/faults/lib.sh. Args: SIM RT CLI PYTHON [case args].
#   ctest --test-dir build -L faults          LANCIO_RT_HIL_KEEP=1 keeps each case's files
# tests/faults/soak.sh (not registered) runs back-to-back plans on a lossy bus for a given time.
include(${PROJECT_SOURCE_DIR}/cmake/LancioHil.cmake)
if(NOT LANCIO_RT_HIL_PYTHON)
  message(STATUS "tests/faults: no python3: the fault cases are not registered")
  return()
endif()

set(_args $<TARGET_FILE:lancio-sim> $<TARGET_FILE:lancio-rt> $<TARGET_FILE:lancio> ${LANCIO_RT_HIL_PYTHON})
set(_dir ${CMAKE_CURRENT_SOURCE_DIR})
function(lancio_fault_case name)
  lancio_add_hil_test(NAME faults_${name} TIMEOUT 120 LABELS faults COMMAND bash ${ARGN})
endfunction()

lancio_fault_case(drop_1 ${_dir}/noisy_bus.sh ${_args} drop 0.01)
lancio_fault_case(drop_5 ${_dir}/noisy_bus.sh ${_args} drop 0.05)
lancio_fault_case(corrupt_1 ${_dir}/noisy_bus.sh ${_args} corrupt 0.01)
lancio_fault_case(muted_board ${_dir}/board_lost.sh ${_args} mute)
lancio_fault_case(bus_off ${_dir}/board_lost.sh ${_args} bus_off)
lancio_fault_case(kill_rt ${_dir}/kill_rt.sh ${_args})
lancio_fault_case(kill_sim ${_dir}/kill_sim.sh ${_args})
lancio_fault_case(second_master ${_dir}/second_master.sh ${_args})
lancio_fault_case(idle_flood ${_dir}/idle_flood.sh ${_args})

# kill -9 of `lancio babble` at random points, --resume each time: 20 trials, nothing lost, the same as uninterrupted.
lancio_add_hil_test(NAME faults_babble_kill9 TIMEOUT 240 LABELS faults COMMAND bash ${_dir}/babble_kill9.sh ${_args})
# A damaged dataset record: info exits 1 naming it, split/train/eval warn and use the rest, resume keeps every
# byte, repair moves it aside; 0 usable trials is an error.
lancio_fault_case(dataset_corrupt ${_dir}/dataset_corrupt.sh ${_args})
# Delayed board replies in lockstep (--delay-ticks): discovery completes, a plan runs, its state N ticks late; a
# delay beyond the configuration timeout faults `configuration`; --delay-ms in lockstep is refused.
lancio_fault_case(sim_delay ${_dir}/sim_delay.sh ${_args})

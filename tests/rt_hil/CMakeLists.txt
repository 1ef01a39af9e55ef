# HIL tests of lancio-rt and the `lancio` CLI against lancio-sim (ctest label `hil`,
# also `rt_hil`). Each case is one bash script run inside ONE hil/with-vcan call: lancio-sim and lancio-rt in
# lockstep on the same vcan, the CLI against lancio-rt's command server, then check.py asserts on what was
# measured (lancio-rt's CAN log, its telemetry, the CLI's JSON). Args of every script: SIM RT CLI PYTHON [MSG].
#   ctest --test-dir build -L rt_hil          LANCIO_RT_HIL_KEEP=1 keeps each case's files (printed)
include(${PROJECT_SOURCE_DIR}/cmake/LancioHil.cmake)

# The checks need a Python 3 (standard library only). Debian's own first: a pyenv shim is a shell script that
# costs seconds per start in the user-mode Linux guest.
find_program(LANCIO_RT_HIL_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
find_program(LANCIO_RT_HIL_PYTHON NAMES python3)
if(NOT LANCIO_RT_HIL_PYTHON)
  message(STATUS "tests/rt_hil: no python3: the rt_hil HIL tests are not registered")
  return()
endif()

set(_args $<TARGET_FILE:lancio-sim> $<TARGET_FILE:lancio-rt> $<TARGET_FILE:lancio> ${LANCIO_RT_HIL_PYTHON})
set(_dir ${CMAKE_CURRENT_SOURCE_DIR})

# An imported plan (1 s of elbow at 10 deg/s, release at step 80): joint travel, hand-open 46 ticks before the
# release step in the CAN log, the ball leaving from the palm near the release point.
lancio_add_hil_test(NAME rt_hil_throw TIMEOUT 60 LABELS rt_hil COMMAND bash ${_dir}/throw.sh ${_args})
# lancio-sim --mute-board 3@0.5 mid-plan: board_silent within 3 ticks, zero velocity to every velocity joint.
lancio_add_hil_test(NAME rt_hil_mute_board TIMEOUT 60 LABELS rt_hil COMMAND bash ${_dir}/mute.sh ${_args})
# ip link set vcan0 down mid-plan for 0.5 s: a fault, no crash, no spinning; up + lancio reset: a new plan runs.
lancio_add_hil_test(NAME rt_hil_interface_down TIMEOUT 60 LABELS rt_hil COMMAND bash ${_dir}/ifdown.sh ${_args})

# lancio stack (the one launcher of lancio-sim + lancio-rt for scripts) and hil/demo/with-stack, its wrapper.
lancio_add_hil_test(NAME rt_hil_stack TIMEOUT 120 LABELS rt_hil COMMAND bash ${_dir}/stack.sh ${_args})

# Realtime mode (no lockstep): a 200-step plan on absolute deadlines against lancio-sim --mode realtime, at the
# wall clock's pace (inside user-mode Linux with the silence tolerance of realtime_uml.toml).
lancio_add_hil_test(NAME rt_hil_realtime TIMEOUT 60 LABELS rt_hil realtime COMMAND bash ${_dir}/realtime.sh ${_args})

# Refused uploads, each with its reason, the loaded plan kept (reject.sh). rt_hil_msg crafts the messages the CLI
# would never send (a CRC-broken plan, a wrong key, a replay, an old sequence); it needs libsodium.
find_package(PkgConfig QUIET)
if(PkgConfig_FOUND)
  pkg_check_modules(LANCIO_RT_HIL_SODIUM QUIET IMPORTED_TARGET libsodium)
endif()
if(LANCIO_RT_HIL_SODIUM_FOUND)
  add_executable(rt_hil_msg rt_hil_msg.cpp)
  target_link_libraries(rt_hil_msg PRIVATE lancio::common PkgConfig::LANCIO_RT_HIL_SODIUM)
  # Over the velocity limit, out of the safety zone, a broken CRC (UNIX socket).
  lancio_add_hil_test(NAME rt_hil_reject_plan TIMEOUT 60 LABELS rt_hil
    COMMAND bash ${_dir}/reject.sh ${_args} $<TARGET_FILE:rt_hil_msg> plan)
  # TCP with a key: a wrong key (HMAC), a replayed message, an old sequence.
  lancio_add_hil_test(NAME rt_hil_reject_auth TIMEOUT 60 LABELS rt_hil
    COMMAND bash ${_dir}/reject.sh ${_args} $<TARGET_FILE:rt_hil_msg> auth)
else()
  message(STATUS "tests/rt_hil: no libsodium: rt_hil_reject_* are not registered")
endif()

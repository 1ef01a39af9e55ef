# Unit tests (gtest, one folder per module) and HIL tests (ctest label `hil`, run through hil/with-vcan).
# Every folder is part of the build; what is left out follows the options only (LANCIO_BUILD_HIL,
# LANCIO_BUILD_HOST, LANCIO_BUILD_BENCHMARKS), never a missing file.
add_subdirectory(common)
add_subdirectory(docs)       # docs/design.md citations
add_subdirectory(socketcan)
add_subdirectory(firmware)   # rt_core, rt_telemetry, lancio-rt
add_subdirectory(server)     # command message format + command server (fake loop)
add_subdirectory(fuzz)       # libFuzzer targets (LANCIO_FUZZ, clang only), else seed-corpus replays
if(LANCIO_BUILD_HIL OR LANCIO_BUILD_HOST)
  add_subdirectory(launch)   # lancio::launch: child processes, programs, readiness waits (built with its users)
endif()
if(LANCIO_BUILD_HIL)
  add_subdirectory(sim)
  add_subdirectory(hil)
endif()
if(LANCIO_BUILD_HOST)
  add_subdirectory(host)           # lancio CLI: plan import, inspect, commands against a server
  add_subdirectory(host_lstm)      # host LSTM: gradients, kernel agreement, training, selection
  add_subdirectory(host_learning)  # datasets (crash safety, split), NARX gradients / kernel agreement / LM, eval
  add_subdirectory(babble)         # lancio babble: trial generator, telemetry -> Trial; HIL sessions, kill -9 + --resume
  add_subdirectory(throwing)       # primitive, ballistics, release-delay quadrature, calibration fit, envelope
  add_subdirectory(planner)        # reach / throw costs, analytic gradients vs finite differences, refusals
  add_subdirectory(experiment)     # targets, reports, CAN-log analysis; HIL: experiment reach / throw on lancio-sim
endif()
if(LANCIO_BUILD_HOST AND LANCIO_BUILD_HIL)
  add_subdirectory(rt_hil)  # HIL: lancio-rt + the lancio CLI against lancio-sim
  add_subdirectory(faults)  # HIL fault campaign (label faults): docs/reliability.md
endif()
if(LANCIO_DEB_ARCH AND NOT CMAKE_CROSSCOMPILING)
  add_subdirectory(packaging)  # the .deb packages of `make package` (label deb, make package-test)
endif()
if(LANCIO_BUILD_BENCHMARKS)
  add_subdirectory(bench)  # Google Benchmark targets (figures in docs/performance.md)
endif()

# Unit tests (gtest, one folder per module) and HIL tests (ctest label `hil`, run through hil/with-vcan).
add_subdirectory(common)
add_subdirectory(docs)  # docs/design.md citations
add_subdirectory(socketcan)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/firmware/CMakeLists.txt)
  add_subdirectory(firmware)  # rt_core, rt_telemetry, lancio-rt
endif()
if(LANCIO_BUILD_HIL)
  add_subdirectory(sim)
  add_subdirectory(hil)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/server/CMakeLists.txt AND TARGET lancio_rt_server)
  add_subdirectory(server)  # command message format + command server (fake loop)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/host/CMakeLists.txt AND TARGET lancio_host_cli AND TARGET lancio_rt_server)
  add_subdirectory(host)  # lancio CLI: plan import, inspect, commands against a server
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/rt_hil/CMakeLists.txt AND TARGET lancio-rt AND TARGET lancio AND TARGET lancio-sim)
  add_subdirectory(rt_hil)  # HIL: lancio-rt + the lancio CLI against lancio-sim
  add_subdirectory(faults)  # HIL fault campaign (label faults): docs/reliability.md
endif()
if(LANCIO_DEB_ARCH AND NOT CMAKE_CROSSCOMPILING)
  add_subdirectory(packaging)  # the .deb packages of `make package` (label deb, make package-test)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/CMakeLists.txt)
  add_subdirectory(fuzz)  # libFuzzer targets (LANCIO_FUZZ, clang only)
endif()
if(LANCIO_BUILD_BENCHMARKS)
  add_subdirectory(bench)  # Google Benchmark targets (figures in docs/performance.md)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/host_lstm/CMakeLists.txt AND TARGET lancio_host_lstm)
  add_subdirectory(host_lstm)  # host LSTM: gradients, kernel agreement, training, selection
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/host_learning/CMakeLists.txt AND TARGET lancio_narx AND TARGET lancio_eval)
  add_subdirectory(host_learning)  # datasets (crash safety, split), NARX gradients / kernel agreement / LM, eval
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/babble/CMakeLists.txt AND TARGET lancio_babble)
  add_subdirectory(babble)  # lancio babble: trial generator, telemetry -> Trial; HIL sessions, kill -9 + --resume
endif()
if(TARGET lancio_throwing)
  add_subdirectory(throwing)  # primitive, ballistics, release-delay quadrature, calibration fit, envelope
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/planner/CMakeLists.txt AND TARGET lancio_planner)
  add_subdirectory(planner)  # reach / throw costs, analytic gradients vs finite differences, refusals
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/experiment/CMakeLists.txt AND TARGET lancio_experiment)
  add_subdirectory(experiment)  # targets, reports, CAN-log analysis; HIL: experiment reach / throw on lancio-sim
endif()

# host/: the `lancio` workstation CLI (upload, start, abort, status, reset, run, inspect, plan import, and the verbs
# of the modules below).
# One module per folder: client (command protocol over UNIX/TCP, HMAC), planio (CSV import, inspect), cli.
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(fmt REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LANCIO_HOST_SODIUM REQUIRED IMPORTED_TARGET libsodium)

add_subdirectory(client)
add_subdirectory(planio)
add_subdirectory(throwing)
# Learning: datasets, NARX training, evaluation.
foreach(_lancio_learning_dir dataset narx eval)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${_lancio_learning_dir}/CMakeLists.txt)
    add_subdirectory(${_lancio_learning_dir})
  endif()
endforeach()
# LSTM training and model selection.
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/lstm/CMakeLists.txt AND TARGET lancio::dataset)
  add_subdirectory(lstm)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/select/CMakeLists.txt)
    add_subdirectory(select)
  endif()
endif()
# Motor babbling: plans run by lancio-rt, telemetry recorded into a dataset.
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/babble/CMakeLists.txt AND TARGET lancio::dataset)
  add_subdirectory(babble)
endif()
# Planning and experiments: reach / throw by NLopt through the learned models, experiments on lancio-sim.
find_package(NLopt REQUIRED)
if(TARGET lancio::narx AND TARGET lancio::host_lstm)
  add_subdirectory(planner)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/experiment/CMakeLists.txt)
    add_subdirectory(experiment)
  endif()
endif()
# The CLI last: it links the learning modules' subcommands.
add_subdirectory(cli)

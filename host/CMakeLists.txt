# host/: the `lancio` workstation CLI (upload, start, abort, status, reset, run, inspect, plan import, and the verbs
# of the modules below). One module per folder; every one is part of the build (a missing folder is a configure
# error, never a silently smaller CLI).
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(fmt REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LANCIO_HOST_SODIUM REQUIRED IMPORTED_TARGET libsodium)
find_package(NLopt REQUIRED)

add_subdirectory(client)  # the command protocol over UNIX/TCP, HMAC
add_subdirectory(planio)  # plan CSV import, inspect
add_subdirectory(throwing)
# Learning: datasets, NARX training, evaluation, LSTM training, model selection.
add_subdirectory(dataset)
add_subdirectory(narx)
add_subdirectory(eval)
add_subdirectory(lstm)
add_subdirectory(select)
# Motor babbling: plans run by lancio-rt, telemetry recorded into a dataset.
add_subdirectory(babble)
# Planning and experiments: reach / throw by NLopt through the learned models, experiments on lancio-sim.
add_subdirectory(planner)
add_subdirectory(experiment)
# The CLI last: it links the learning modules' subcommands.
add_subdirectory(cli)

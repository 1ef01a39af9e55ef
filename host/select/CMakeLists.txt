# lancio::host_select — `lancio select narx|lstm`: random search, leaderboard, best model, the journal of finished
# runs (src/journal.cpp) and the workers that train them on threads and, built with MPI, on every rank under
# mpirun (src/workers.cpp). NARX needs the NARX trainer (lancio::narx); without it `select narx` reports that it is
# unavailable. MPI is optional (LANCIO_WITH_MPI, on by default): Open MPI from Debian (libopenmpi-dev) when
# present; without it `lancio select` runs in one process, as before.
option(LANCIO_WITH_MPI "lancio select over MPI when an MPI library is found" ON)
add_library(lancio_host_select STATIC src/select.cpp src/journal.cpp src/workers.cpp)
add_library(lancio::host_select ALIAS lancio_host_select)
target_include_directories(lancio_host_select PUBLIC include)
target_link_libraries(lancio_host_select PUBLIC lancio::common lancio::host_commands lancio::host_lstm CLI11::CLI11
  nlohmann_json::nlohmann_json PRIVATE lancio::dataset fmt::fmt Threads::Threads PkgConfig::LANCIO_HOST_SODIUM)
if(TARGET lancio::narx)
  target_link_libraries(lancio_host_select PRIVATE lancio::narx)
  target_compile_definitions(lancio_host_select PRIVATE LANCIO_SELECT_HAVE_NARX=1)
else()
  target_compile_definitions(lancio_host_select PRIVATE LANCIO_SELECT_HAVE_NARX=0)
  message(STATUS "host/select: lancio::narx not found, `lancio select narx` will report it is unavailable")
endif()
if(LANCIO_WITH_MPI)
  find_package(MPI COMPONENTS C QUIET)
endif()
if(MPI_C_FOUND)
  target_link_libraries(lancio_host_select PRIVATE MPI::MPI_C)
  # The C API only (mpi.h would otherwise pull in the deprecated C++ bindings, which need libmpi_cxx).
  target_compile_definitions(lancio_host_select PRIVATE LANCIO_SELECT_HAVE_MPI=1 OMPI_SKIP_MPICXX=1 MPICH_SKIP_MPICXX=1)
  set_property(GLOBAL PROPERTY LANCIO_SELECT_MPI ON)
  message(STATUS "host/select: MPI ${MPI_C_VERSION}: `mpirun lancio select` spreads the runs over the ranks")
else()
  target_compile_definitions(lancio_host_select PRIVATE LANCIO_SELECT_HAVE_MPI=0)
  message(STATUS "host/select: no MPI (libopenmpi-dev), `lancio select` runs in one process")
endif()
target_compile_features(lancio_host_select PUBLIC cxx_std_20)

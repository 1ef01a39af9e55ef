cmake_minimum_required(VERSION 3.25)
project(lancio VERSION 0.1.0 LANGUAGES C CXX)

# lancio: a learned Cartesian controller for an iCub-like arm. See README.md and docs/design.md.
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(LANCIO_BUILD_TESTS "Build unit and HIL tests" ON)
option(LANCIO_BUILD_HIL "Build the HIL simulator (needs ODE)" ON)
option(LANCIO_BUILD_HOST "Build the host CLI (needs NLopt)" ON)
option(LANCIO_BUILD_BENCHMARKS "Build Google Benchmark targets" ON)
option(LANCIO_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)

# The version lancio-rt --version prints and the .deb packages carry (packaging/): project(VERSION), or another one
# given at configure time (e.g. the upgrade test's next version). A Debian version: digits first, then [A-Za-z0-9.+~-].
set(LANCIO_VERSION_OVERRIDE "" CACHE STRING "Version of the binaries and packages instead of project(VERSION)")
if(LANCIO_VERSION_OVERRIDE)
  set(LANCIO_VERSION ${LANCIO_VERSION_OVERRIDE})
else()
  set(LANCIO_VERSION ${PROJECT_VERSION})
endif()
if(NOT LANCIO_VERSION MATCHES "^[0-9][A-Za-z0-9.+~-]*$")
  message(FATAL_ERROR "LANCIO_VERSION_OVERRIDE '${LANCIO_VERSION}' is not a Debian version (digits first, then "
                      "letters, digits and . + ~ -)")
endif()
# Where the .deb packages put the files (CPACK_PACKAGING_INSTALL_PREFIX); `cmake --install` uses CMAKE_INSTALL_PREFIX.
set(LANCIO_PACKAGE_PREFIX /usr)

# Warnings as errors for every target we own.
add_compile_options(-Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion -Werror)

if(LANCIO_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  # GCC 12 reports false maybe-uninitialized warnings inside libstdc++ (std::regex, std::function) under ASan.
  add_compile_options(-Wno-maybe-uninitialized)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Threads REQUIRED)

if(LANCIO_BUILD_TESTS)
  enable_testing()
  if(CMAKE_CROSSCOMPILING)
    include(${CMAKE_SOURCE_DIR}/toolchain/googletest-from-source.cmake)  # the target's GoogleTest
  else()
    find_package(GTest REQUIRED)
  endif()
  include(GoogleTest)
  include(${CMAKE_SOURCE_DIR}/cmake/LancioHil.cmake)  # lancio_add_hil_test(): runs a test through hil/with-vcan
endif()
if(LANCIO_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
endif()

add_subdirectory(common)
add_subdirectory(firmware)
if(LANCIO_BUILD_HIL)
  add_subdirectory(hil)
endif()
if(LANCIO_BUILD_HOST)
  add_subdirectory(host)
endif()
add_subdirectory(packaging)  # CPack: the .deb packages lancio-rt and lancio (make package); after every install rule
if(LANCIO_BUILD_TESTS)
  add_subdirectory(tests)
endif()

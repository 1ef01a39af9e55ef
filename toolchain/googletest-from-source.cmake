# googletest-from-source.cmake — GoogleTest for the target of a cross build (included by the top-level
# CMakeLists.txt when CMAKE_CROSSCOMPILING). The host's libgtest is x86-64, so GoogleTest is compiled for the target
# from Debian's sources (package googletest, /usr/src/googletest); nothing is downloaded. Defines GTest::gtest and
# GTest::gtest_main as find_package(GTest) does. A target GoogleTest found under CMAKE_FIND_ROOT_PATH is used instead.
set(LANCIO_GTEST_SOURCE_DIR /usr/src/googletest CACHE PATH "GoogleTest sources built for the cross target")
find_package(GTest QUIET)
if(GTest_FOUND)
  message(STATUS "GoogleTest: the target's (${GTest_DIR})")
elseif(EXISTS ${LANCIO_GTEST_SOURCE_DIR}/CMakeLists.txt)
  message(STATUS "GoogleTest: built for ${CMAKE_SYSTEM_PROCESSOR} from ${LANCIO_GTEST_SOURCE_DIR}")
  set(BUILD_GMOCK OFF CACHE BOOL "" FORCE)
  set(INSTALL_GTEST OFF CACHE BOOL "" FORCE)   # `cmake --install` installs lancio, not GoogleTest
  set(gtest_force_shared_crt OFF CACHE BOOL "")
  add_subdirectory(${LANCIO_GTEST_SOURCE_DIR} ${CMAKE_BINARY_DIR}/_googletest EXCLUDE_FROM_ALL SYSTEM)
  # Not our code: drop the project's warnings-as-errors (inherited directory options) from its targets.
  set_property(TARGET gtest gtest_main PROPERTY COMPILE_OPTIONS "")
else()
  message(FATAL_ERROR "Cross build with tests: no GoogleTest for ${CMAKE_SYSTEM_PROCESSOR}. Install Debian's "
                      "googletest package (sources in /usr/src/googletest) or set LANCIO_GTEST_SOURCE_DIR, or "
                      "configure with -DLANCIO_BUILD_TESTS=OFF.")
endif()

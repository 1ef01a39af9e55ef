# The .deb packages `make package` puts into LANCIO_PACKAGE_DIR (packaging/): ctest label `deb`, run by
# `make package-test` (and so by .ci/run), not by `make test` (the packages need the cross build too).
# Tests that install packages run only as root and skip (exit 77, saying why) otherwise; see check_deb.py.
set(LANCIO_PACKAGE_DIR ${PROJECT_SOURCE_DIR}/build/packages CACHE PATH "Where `make package` puts the .deb packages")
find_package(Python3 REQUIRED COMPONENTS Interpreter)
set(_check ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/check_deb.py)
set(_v ${LANCIO_VERSION})
set(_rt ${LANCIO_PACKAGE_DIR}/lancio-rt_${_v}_${LANCIO_DEB_ARCH}.deb)
set(_rt_arm64 ${LANCIO_PACKAGE_DIR}/lancio-rt_${_v}_arm64.deb)
set(_host ${LANCIO_PACKAGE_DIR}/lancio_${_v}_${LANCIO_DEB_ARCH}.deb)

set(_tests)
macro(lancio_deb_test name)
  add_test(NAME deb.${name} COMMAND ${_check} ${ARGN})
  list(APPEND _tests deb.${name})
endmacro()

# The robot's package, built here and (cross) for arm64.
lancio_deb_test(contents.lancio-rt.${LANCIO_DEB_ARCH} contents ${_rt} --kind rt --version ${_v} --arch ${LANCIO_DEB_ARCH})
lancio_deb_test(lintian.lancio-rt.${LANCIO_DEB_ARCH} lintian ${_rt})
if(NOT LANCIO_DEB_ARCH STREQUAL "arm64")
  lancio_deb_test(contents.lancio-rt.arm64 contents ${_rt_arm64} --kind rt --version ${_v} --arch arm64)
  lancio_deb_test(lintian.lancio-rt.arm64 lintian ${_rt_arm64})
endif()
lancio_deb_test(qemu.lancio-rt.arm64 qemu ${_rt_arm64} --version ${_v})

# The workstation package.
if(TARGET lancio)
  set(_sim)
  if(TARGET lancio-sim)
    set(_sim --with-sim)
  endif()
  lancio_deb_test(contents.lancio.${LANCIO_DEB_ARCH} contents ${_host} --kind host --version ${_v}
                  --arch ${LANCIO_DEB_ARCH} --source ${PROJECT_SOURCE_DIR} ${_sim})
  lancio_deb_test(lintian.lancio.${LANCIO_DEB_ARCH} lintian ${_host})
  set(_install_host ${_host})
else()
  set(_install_host)
endif()

# On this machine, as root: install + remove, and the upgrade from this version to the next (built here into
# packaging-next with LANCIO_VERSION_OVERRIDE) keeping an edited /etc/lancio/lancio-rt.toml.
lancio_deb_test(install install ${_rt} ${_install_host} --version ${_v})
lancio_deb_test(upgrade upgrade ${_rt} --version ${_v} --source ${PROJECT_SOURCE_DIR}
                --build ${CMAKE_CURRENT_BINARY_DIR}/packaging-next --cmake-arg=-G${CMAKE_GENERATOR}
                --cmake-arg=-DCMAKE_BUILD_TYPE=Release --cmake-arg=-DCMAKE_CXX_COMPILER=${CMAKE_CXX_COMPILER}
                --cmake-arg=-DCMAKE_C_COMPILER=${CMAKE_C_COMPILER} --cmake-arg=-DLANCIO_RT_CAN=${LANCIO_RT_CAN}
                --cmake-arg=-DLANCIO_RT_CONFIG_FILE=${LANCIO_RT_CONFIG_FILE})

set_tests_properties(${_tests} PROPERTIES LABELS deb SKIP_RETURN_CODE 77 TIMEOUT 300)
# dpkg has one lock: the two that install take turns. The upgrade test compiles lancio-rt once more.
set_tests_properties(deb.install deb.upgrade PROPERTIES RESOURCE_LOCK lancio_dpkg)
set_tests_properties(deb.upgrade PROPERTIES TIMEOUT 1200)

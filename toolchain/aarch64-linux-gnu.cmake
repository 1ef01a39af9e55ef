# Cross build for aarch64 Linux with Debian's cross compilers (g++-aarch64-linux-gnu); tests run under qemu-user.
#   cmake --preset aarch64 && cmake --build --preset aarch64 && ctest --preset aarch64
# The target's C/C++ runtime is Debian's /usr/aarch64-linux-gnu. Libraries, headers and CMake packages are looked
# for there only (never the host's /usr/include or /usr/lib), except the header-only libraries the firmware uses
# (Eigen, CLI11, toml++): those are seen through a small overlay of links to exactly their host directories
# (toolchain/header-overlay.cmake), so the host's /usr/include as a whole never enters the target's search path.
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(LANCIO_TARGET_TRIPLE aarch64-linux-gnu)
set(CMAKE_C_COMPILER ${LANCIO_TARGET_TRIPLE}-gcc)
set(CMAKE_CXX_COMPILER ${LANCIO_TARGET_TRIPLE}-g++)

set(LANCIO_TARGET_RUNTIME /usr/${LANCIO_TARGET_TRIPLE})
include(${CMAKE_CURRENT_LIST_DIR}/header-overlay.cmake)

set(CMAKE_FIND_ROOT_PATH ${LANCIO_TARGET_RUNTIME} ${LANCIO_HEADER_OVERLAY})
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)   # build tools (python3, ...) run on the host
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)    # e.g. not the host's GTestConfig.cmake (x86-64 libraries)

# pkg-config: the target's .pc files only (Debian multiarch /usr/lib/<triple>/pkgconfig, e.g. from
# `libsodium-dev:arm64`, and arch-independent ones), never the host's x86-64 libraries.
set(ENV{PKG_CONFIG_LIBDIR} "/usr/lib/${LANCIO_TARGET_TRIPLE}/pkgconfig:${LANCIO_TARGET_RUNTIME}/lib/pkgconfig:/usr/share/pkgconfig")
set(ENV{PKG_CONFIG_PATH} "")

# Target binaries (unit tests, gtest_discover_tests at build time) run under qemu-user with the target's runtime.
find_program(LANCIO_QEMU qemu-${CMAKE_SYSTEM_PROCESSOR} NO_CMAKE_FIND_ROOT_PATH)
if(LANCIO_QEMU)
  # LD_LIBRARY_PATH: the cross runtime's libc beside its loader. With Debian's arm64 multiarch libc also installed
  # (make deps-package), the loader would otherwise take libc from /lib/aarch64-linux-gnu, another build than
  # itself, and threaded tests hang (seen: SpscRing.TwoThreads for minutes).
  set(CMAKE_CROSSCOMPILING_EMULATOR ${LANCIO_QEMU} -L ${LANCIO_TARGET_RUNTIME} -E
      LD_LIBRARY_PATH=${LANCIO_TARGET_RUNTIME}/lib)
else()
  message(WARNING "qemu-${CMAKE_SYSTEM_PROCESSOR} not found (Debian package qemu-user): tests cannot run here")
endif()

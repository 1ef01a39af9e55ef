# header-overlay.cmake — included by the cross toolchain files.
# Header-only libraries are architecture independent, so the host's copies serve the target. Rather than adding the
# host's /usr/include to the target's search path (it would shadow the target's libc and Linux headers), the build
# tree gets a small root directory of links to exactly those libraries, which the toolchain file adds to
# CMAKE_FIND_ROOT_PATH:
#   <build>/header-overlay/include/{eigen3,CLI,toml++}  ->  /usr/include/...   (find_path finds only these)
#   <build>/header-overlay/share/eigen3/cmake           ->  /usr/share/eigen3/cmake
#       (Eigen3Config.cmake derives its include directory from its own location: <overlay>/include/eigen3)
# A header-only library missing on the host is skipped here; the project's own checks then report it.
if(NOT LANCIO_HEADER_OVERLAY)
  set(LANCIO_HEADER_OVERLAY ${CMAKE_BINARY_DIR}/header-overlay)
endif()
set(LANCIO_HOST_HEADER_ONLY "eigen3;CLI;toml++" CACHE STRING
    "Header-only libraries under the host's /usr/include that the cross build may use")
# try_compile projects re-read the toolchain file: give them the same overlay.
list(APPEND CMAKE_TRY_COMPILE_PLATFORM_VARIABLES LANCIO_HEADER_OVERLAY LANCIO_HOST_HEADER_ONLY)

set(_lancio_links)
foreach(_dir IN LISTS LANCIO_HOST_HEADER_ONLY)
  list(APPEND _lancio_links "include/${_dir}=/usr/include/${_dir}")
endforeach()
if("eigen3" IN_LIST LANCIO_HOST_HEADER_ONLY)
  list(APPEND _lancio_links "share/eigen3/cmake=/usr/share/eigen3/cmake")
endif()
foreach(_link IN LISTS _lancio_links)
  string(REPLACE "=" ";" _pair "${_link}")
  list(GET _pair 0 _name)
  list(GET _pair 1 _target)
  set(_path ${LANCIO_HEADER_OVERLAY}/${_name})
  if(IS_DIRECTORY ${_target} AND NOT IS_SYMLINK ${_path})
    cmake_path(GET _path PARENT_PATH _parent)
    file(MAKE_DIRECTORY ${_parent})
    file(CREATE_LINK ${_target} ${_path} SYMBOLIC)
  endif()
endforeach()
unset(_lancio_links)

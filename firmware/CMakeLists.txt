# Firmware modules: everything lancio-rt runs. Cross-compiles with only Eigen headers and the C/C++ runtime.
add_subdirectory(socketcan)
foreach(module telemetry core)  # lancio::rt_telemetry, lancio::rt_core
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/server/CMakeLists.txt)
  add_subdirectory(server)  # lancio::rt_server: the command server thread (UNIX socket / TCP + HMAC)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/app/CMakeLists.txt)
  add_subdirectory(app)  # lancio-rt
endif()

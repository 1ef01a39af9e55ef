# Unit tests (gtest, one folder per module) and HIL tests (ctest label `hil`, run through hil/with-vcan).
add_subdirectory(common)
add_subdirectory(socketcan)
if(LANCIO_BUILD_HIL)
  add_subdirectory(sim)
  add_subdirectory(hil)
endif()

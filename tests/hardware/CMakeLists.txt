# Hardware back-ends against their protocol emulators (loopback TCP, pseudo-terminals).
if(NOT TARGET sonospine_emulators)
  add_subdirectory(${PROJECT_SOURCE_DIR}/tools/emulators ${PROJECT_BINARY_DIR}/tools/emulators)
endif()
sonospine_add_test(test_hardware
  SOURCES test_xarm_protocol.cpp test_xarm_client.cpp test_ft300_protocol.cpp test_ft300.cpp
  LIBS sonospine::hardware sonospine::emulators)


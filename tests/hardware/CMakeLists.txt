# Hardware back-ends against their protocol emulators (loopback TCP, pseudo-terminals).
if(NOT TARGET sonospine_emulators)
  add_subdirectory(${PROJECT_SOURCE_DIR}/tools/emulators ${PROJECT_BINARY_DIR}/tools/emulators)
endif()
sonospine_add_test(test_hardware
  SOURCES test_xarm_protocol.cpp test_xarm_client.cpp test_ft300_protocol.cpp test_ft300.cpp
  LIBS sonospine::hardware sonospine::emulators)

# The bring-up commands against the emulators (exit codes and printed values).
if(TARGET sonospine)
  add_test(NAME cli_hardware_bringup
    COMMAND ${CMAKE_COMMAND} -DBIN=$<TARGET_FILE:sonospine> -DXARM_EMU=$<TARGET_FILE:xarm_emulator>
            -DFT300_EMU=$<TARGET_FILE:ft300_emulator> -P ${CMAKE_CURRENT_SOURCE_DIR}/check_cli_hardware.cmake)
  set_tests_properties(cli_hardware_bringup PROPERTIES TIMEOUT 60)
endif()

# Planning from point cloud files (PCD/PLY) against planning on the twin.
sonospine_add_test(test_cloud_input SOURCES test_cloud_input.cpp LIBS sonospine::scan)
# PCL writes the reference files our readers must read (every PCD encoding, PLY).
find_package(PCL 1.12 REQUIRED COMPONENTS common io)
target_include_directories(test_cloud_input SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_link_libraries(test_cloud_input PRIVATE ${PCL_LIBRARIES})

# The scan session on HardwareScanIo against the xArm and FT300 emulators (real time, ~10 s each).
sonospine_add_test(test_hardware_scan SERIAL SOURCES test_hardware_scan.cpp LIBS sonospine::scan sonospine::emulators)

# sonospine scan --robot against the emulator programs (options, connect, session, summary).
if(TARGET sonospine)
  add_test(NAME cli_scan_hardware
    COMMAND ${CMAKE_COMMAND} -DBIN=$<TARGET_FILE:sonospine> -DXARM_EMU=$<TARGET_FILE:xarm_emulator>
            -DFT300_EMU=$<TARGET_FILE:ft300_emulator> -DPYTHON=${Python3_EXECUTABLE}
            -DMAKE_PCD=${CMAKE_CURRENT_SOURCE_DIR}/make_back_pcd.py -DWORK=${CMAKE_CURRENT_BINARY_DIR}/cli_scan_hardware
            -P ${CMAKE_CURRENT_SOURCE_DIR}/check_cli_scan_hardware.cmake)
  set_tests_properties(cli_scan_hardware PROPERTIES TIMEOUT 120 RUN_SERIAL TRUE)
endif()

# Hostile point clouds, camera poses and emulator arguments (tests/hardware/hostile_inputs.py):
# each exits 1 or 2 with one printable error line naming what was expected, never a signal.
if(TARGET sonospine AND Python3_Interpreter_FOUND)
  add_test(NAME cli_hostile_inputs
    COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/check_hostile_inputs.py $<TARGET_FILE:sonospine>
            $<TARGET_FILE:xarm_emulator> $<TARGET_FILE:ft300_emulator> ${CMAKE_CURRENT_BINARY_DIR}/cli_hostile_inputs)
  set_tests_properties(cli_hostile_inputs PROPERTIES TIMEOUT 180)
endif()

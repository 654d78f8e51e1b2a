# scan stage: planner (references from perception) and the session state machine.
add_library(sonospine_scan scan_path.cpp scan_planner.cpp scan_session.cpp session_phases.cpp scan_output_dir.cpp spine_line_tracker.cpp twin_scan_io.cpp scan_outputs.cpp scan_imaging.cpp scan_report.cpp fault_injection.cpp)
add_library(sonospine::scan ALIAS sonospine_scan)
target_include_directories(sonospine_scan PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_scan PUBLIC sonospine::perception sonospine::control sonospine::lfd sonospine::sim sonospine::ultrasound sonospine::detector sonospine::imaging sonospine::io nlohmann_json::nlohmann_json PRIVATE sonospine_warnings)

# Point clouds from files (PCD/PLY through PCL's IO) for planning without the twin's camera.
find_package(PCL 1.12 REQUIRED COMPONENTS common io)
target_sources(sonospine_scan PRIVATE cloud_input.cpp)
target_include_directories(sonospine_scan SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_link_libraries(sonospine_scan PRIVATE ${PCL_LIBRARIES})

# ScanIo on the real xArm + FT300 (velocity mode through XArmClient).
target_sources(sonospine_scan PRIVATE hardware_scan_io.cpp)
target_link_libraries(sonospine_scan PUBLIC sonospine::hardware)

# Ultrasound frames from an OpenIGTLink server (PLUS) as the scan's image input.
target_sources(sonospine_scan PRIVATE received_ultrasound.cpp)
target_link_libraries(sonospine_scan PUBLIC sonospine::stream)

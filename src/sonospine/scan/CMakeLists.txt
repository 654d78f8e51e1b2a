# scan stage: planner (references from perception) and the session state machine.
add_library(sonospine_scan scan_path.cpp scan_planner.cpp)
add_library(sonospine::scan ALIAS sonospine_scan)
target_include_directories(sonospine_scan PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_scan PUBLIC sonospine::perception sonospine::control PRIVATE sonospine_warnings)

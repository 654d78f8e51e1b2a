sonospine_add_test(test_scan SOURCES test_scan_planner.cpp test_scan_session.cpp test_spine_line_tracker.cpp test_scan_imaging.cpp test_session_state.cpp LIBS sonospine::scan)
if(TARGET sonospine)
  # sonospine scan end to end: a 2 s sweep writes every file and summary key.
  add_test(NAME cmd_scan COMMAND ${CMAKE_COMMAND} -DBIN=$<TARGET_FILE:sonospine> -DWORK=${CMAKE_CURRENT_BINARY_DIR}/cmd_scan
                                 -DPYTHON=${Python3_EXECUTABLE} -DCHECK=${CMAKE_CURRENT_SOURCE_DIR}/check_summary.py
                                 -P ${CMAKE_CURRENT_SOURCE_DIR}/check_cmd_scan.cmake)
endif()

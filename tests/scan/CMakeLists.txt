sonospine_add_test(test_scan SOURCES test_scan_planner.cpp LIBS sonospine::scan)

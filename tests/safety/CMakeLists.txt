# Safety: supervisor watchdogs and commands, fault injection, closed-loop scans with faults.
sonospine_add_test(test_safety SOURCES test_supervisor.cpp test_fault_injection.cpp test_fault_scans.cpp LIBS sonospine::scan)

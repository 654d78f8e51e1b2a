# Safety: supervisor watchdogs and commands, fault injection, closed-loop scans with faults.
sonospine_add_test(test_safety SOURCES test_supervisor.cpp test_fault_injection.cpp test_fault_scans.cpp test_truth_figures.cpp test_hostile_session.cpp
                   LIBS sonospine::scan)
if(TARGET sonospine AND Python3_Interpreter_FOUND)
  # Crash safety: sonospine scan killed with SIGKILL mid-sweep, the surviving
  # scan.seq.mha reconstructs with every frame counted before the kill.
  add_test(NAME safety_crash_kill9
           COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/check_crash_safety.py $<TARGET_FILE:sonospine>
                   ${CMAKE_CURRENT_BINARY_DIR}/crash_kill9)
  set_tests_properties(safety_crash_kill9 PROPERTIES TIMEOUT 300)
  # SIGTERM and SIGHUP mid-sweep release, retract and write the files;
  # SIGINT during the reconstruction keeps summary.json and log.csv.
  add_test(NAME safety_stop_signals
           COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/check_stop_signals.py $<TARGET_FILE:sonospine>
                   ${CMAKE_CURRENT_BINARY_DIR}/stop_signals)
  set_tests_properties(safety_stop_signals PROPERTIES TIMEOUT 400)
endif()

# The scan report (DIR/report.html) and the benchmark command.
sonospine_add_test(test_scan_report SOURCES test_scan_report.cpp LIBS sonospine::scan)
if(TARGET sonospine AND Python3_Interpreter_FOUND)
  # A short scan's report in headless Chromium: every plot drawn, no errors, a screenshot.
  # Skipped (77) when Chromium is not installed.
  add_test(NAME report_page
           COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/check_report_page.py --scan $<TARGET_FILE:sonospine>
                   --out ${CMAKE_CURRENT_BINARY_DIR}/report_scan --coronal
                   --screenshot ${CMAKE_CURRENT_BINARY_DIR}/report_scan/report.png)
  set_tests_properties(report_page PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300)
  # The checker fails on a page without data (the bare template).
  add_test(NAME report_page_rejects_template
           COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/check_report_page.py
                   ${PROJECT_SOURCE_DIR}/report/dist/report_template.html)
  set_tests_properties(report_page_rejects_template PROPERTIES WILL_FAIL TRUE SKIP_RETURN_CODE 77 TIMEOUT 120)
endif()
if(TARGET sonospine AND Python3_Interpreter_FOUND)
  # sonospine bench --quick --json: every figure present with median, p99 and a baseline (the shape, not the timings).
  add_test(NAME cmd_bench COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/check_bench_json.py $<TARGET_FILE:sonospine>)
  set_tests_properties(cmd_bench PROPERTIES TIMEOUT 300)
endif()

# Bring-up commands against the emulators:
#   cmake -DBIN=<sonospine> -DXARM_EMU=<xarm_emulator> -DFT300_EMU=<ft300_emulator> -P check_cli_hardware.cmake
# Checks exit codes, the printed readings and the one-line errors.

function(expect_rc what rc want err)
  if(NOT rc EQUAL want)
    message(FATAL_ERROR "${what}: exit code ${rc}, expected ${want}; stderr: ${err}")
  endif()
endfunction()

# 1. sonospine ft300: five lines "Fx Fy Fz Mx My Mz" with the emulated values.
execute_process(COMMAND "${FT300_EMU}" --wrench 1.5,-2.25,12,0.125,-0.5,0.01
                        --run "${BIN}" ft300 --port {device} --samples 5
                OUTPUT_VARIABLE out ERROR_VARIABLE err RESULT_VARIABLE rc TIMEOUT 20)
expect_rc("ft300" "${rc}" 0 "${err}")
string(REGEX MATCHALL "[^\n]+" lines "${out}")
list(LENGTH lines n)
if(NOT n EQUAL 5)
  message(FATAL_ERROR "ft300: ${n} lines instead of 5:\n${out}")
endif()
foreach(line IN LISTS lines)
  if(NOT line STREQUAL "1.50 -2.25 12.00 0.125 -0.500 0.010")
    message(FATAL_ERROR "ft300: unexpected reading '${line}'")
  endif()
endforeach()
if(NOT err MATCHES "firmware FTS-3.0.1, serial ABC-1234")
  message(FATAL_ERROR "ft300: sensor information missing from stderr: ${err}")
endif()

# 2. A port that cannot be opened: exit 1 and one error line naming it.
execute_process(COMMAND "${BIN}" ft300 --port /dev/does-not-exist-ttyUSB9
                OUTPUT_VARIABLE out ERROR_VARIABLE err RESULT_VARIABLE rc TIMEOUT 20)
expect_rc("ft300 missing port" "${rc}" 1 "${err}")
if(NOT err STREQUAL "error: FT300 /dev/does-not-exist-ttyUSB9: cannot open: No such file or directory\n")
  message(FATAL_ERROR "ft300 missing port: stderr '${err}'")
endif()

# 3. sonospine xarm --state: JSON with the emulated state.
execute_process(COMMAND "${XARM_EMU}" --run "${BIN}" xarm --host 127.0.0.1 --port {command_port}
                        --report-port {realtime_port} --state
                OUTPUT_VARIABLE out ERROR_VARIABLE err RESULT_VARIABLE rc TIMEOUT 20)
expect_rc("xarm --state" "${rc}" 0 "${err}")
string(JSON version GET "${out}" version)
string(JSON state GET "${out}" state)
string(JSON mode GET "${out}" mode)
string(JSON err_code GET "${out}" error_code)
string(JSON q1 GET "${out}" q_rad 1)
string(JSON x GET "${out}" tcp_position_m 0)
string(JSON health GET "${out}" report_health)
if(NOT version STREQUAL "6,6,XI1304,AC1303,v2.3.0" OR NOT state EQUAL 4 OR NOT mode EQUAL 0 OR NOT err_code EQUAL 0)
  message(FATAL_ERROR "xarm --state: unexpected values:\n${out}")
endif()
if(q1 LESS -0.500001 OR q1 GREATER -0.499999 OR x LESS 0.2999999 OR x GREATER 0.3000001 OR NOT health STREQUAL "ok")
  message(FATAL_ERROR "xarm --state: unexpected joint or TCP values:\n${out}")
endif()

# 4. The human-readable summary on the 30003 stream.
execute_process(COMMAND "${XARM_EMU}" --run "${BIN}" xarm --host 127.0.0.1 --port {command_port}
                        --report-port {develop_port} --report dev
                OUTPUT_VARIABLE out ERROR_VARIABLE err RESULT_VARIABLE rc TIMEOUT 20)
expect_rc("xarm" "${rc}" 0 "${err}")
foreach(want "firmware: 6,6,XI1304,AC1303,v2.3.0" "state 4 \\(stopped\\), mode 0" "report: port [0-9]+ \\(30003 layout\\), [0-9.]+ Hz")
  if(NOT out MATCHES "${want}")
    message(FATAL_ERROR "xarm: '${want}' missing from:\n${out}")
  endif()
endforeach()

# 5. Nothing listening: exit 1 and one error line.
execute_process(COMMAND "${BIN}" xarm --host 127.0.0.1 --port 1 --report-port 2
                OUTPUT_VARIABLE out ERROR_VARIABLE err RESULT_VARIABLE rc TIMEOUT 20)
expect_rc("xarm refused" "${rc}" 1 "${err}")
if(NOT err MATCHES "^error: xArm 127.0.0.1: command port: connect to 127.0.0.1:1: Connection refused\n$")
  message(FATAL_ERROR "xarm refused: stderr '${err}'")
endif()

# 6. The report layout that does not match the port: refused, nothing decoded printed.
execute_process(COMMAND "${XARM_EMU}" --run "${BIN}" xarm --host 127.0.0.1 --port {command_port}
                        --report-port {realtime_port} --report dev
                OUTPUT_VARIABLE out ERROR_VARIABLE err RESULT_VARIABLE rc TIMEOUT 20)
expect_rc("xarm --report dev on the 30000 port" "${rc}" 1 "${err}")
if(NOT err MATCHES "error: xArm 127.0.0.1: report stream \\(port [0-9]+\\): report frame length 784 outside 87..495 bytes: stream corrupt, or of the other report layout \\(30000\\)"
   OR out MATCHES "q \\(deg\\)")
  message(FATAL_ERROR "xarm --report dev on the 30000 port: stdout '${out}' stderr '${err}'")
endif()
execute_process(COMMAND "${XARM_EMU}" --run "${BIN}" xarm --host 127.0.0.1 --port {command_port}
                        --report-port {develop_port} --report realtime
                OUTPUT_VARIABLE out ERROR_VARIABLE err RESULT_VARIABLE rc TIMEOUT 20)
expect_rc("xarm --report realtime on the 30003 port" "${rc}" 1 "${err}")
if(NOT err MATCHES "report frame length 87 outside 496..8192 bytes: stream corrupt, or of the other report layout \\(30003\\)")
  message(FATAL_ERROR "xarm --report realtime on the 30003 port: stderr '${err}'")
endif()

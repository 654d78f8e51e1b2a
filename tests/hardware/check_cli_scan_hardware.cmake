# sonospine scan --robot against the xArm and FT300 emulator programs:
#   cmake -DBIN=... -DXARM_EMU=... -DFT300_EMU=... -DPYTHON=... -DMAKE_PCD=... -DWORK=... -P check_cli_scan_hardware.cmake
# The emulators have no patient and the emulated arm starts with the probe
# turned 180 deg about z from the sweep direction, so the approach turns joint 6
# fast: the run must connect, command the arm, fault in the supervisor, retract
# and write its summary (exit 3, aborted, a hardware block with the counters).
file(REMOVE_RECURSE "${WORK}")
file(MAKE_DIRECTORY "${WORK}")
execute_process(COMMAND "${PYTHON}" "${MAKE_PCD}" "${WORK}/back.pcd" RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "make_back_pcd.py failed")
endif()
set(POSE 0.334,0,0.75,0,0.7071068,0.7071068,0)

# Missing --ft: a clear error before anything connects.
execute_process(COMMAND "${BIN}" scan --robot xarm://127.0.0.1 --mode velocity --cloud "${WORK}/back.pcd" --camera-pose ${POSE}
                        --path-range -0.03,0.03,0.334 --out "${WORK}/x"
                ERROR_VARIABLE err RESULT_VARIABLE rc TIMEOUT 20)
if(NOT rc EQUAL 1 OR NOT err MATCHES "--robot needs --ft")
  message(FATAL_ERROR "missing --ft: exit ${rc}, stderr: ${err}")
endif()

# --igtl-port without --ultrasound: the hardware scan has no B-mode frames of its own.
execute_process(COMMAND "${BIN}" scan --robot xarm://127.0.0.1 --ft /dev/null --mode velocity --cloud "${WORK}/back.pcd"
                        --camera-pose ${POSE} --path-range -0.03,0.03,0.334 --igtl-port 0 --out "${WORK}/x"
                ERROR_VARIABLE err RESULT_VARIABLE rc TIMEOUT 20)
if(NOT rc EQUAL 1 OR NOT err MATCHES "on hardware they come from --ultrasound")
  message(FATAL_ERROR "--igtl-port without --ultrasound: exit ${rc}, stderr: ${err}")
endif()
# --ultrasound where no server listens: a clear error before the sensor or the arm is touched.
execute_process(COMMAND "${BIN}" scan --robot xarm://127.0.0.1 --ft /dev/null --mode velocity --cloud "${WORK}/back.pcd"
                        --camera-pose ${POSE} --path-range -0.03,0.03,0.334 --ultrasound igtl://127.0.0.1:1 --out "${WORK}/x"
                ERROR_VARIABLE err RESULT_VARIABLE rc TIMEOUT 20)
if(NOT rc EQUAL 1 OR NOT err MATCHES "--ultrasound: no OpenIGTLink server at 127.0.0.1:1")
  message(FATAL_ERROR "--ultrasound without a server: exit ${rc}, stderr: ${err}")
endif()

execute_process(COMMAND "${FT300_EMU}" --run "${XARM_EMU}" --run "${BIN}" scan
                        --robot "xarm://127.0.0.1:{command_port}?report={realtime_port}" --ft {device} --mode velocity
                        --cloud "${WORK}/back.pcd" --camera-pose ${POSE} --path-range -0.03,0.03,0.334 --out "${WORK}/out"
                OUTPUT_VARIABLE out ERROR_VARIABLE err RESULT_VARIABLE rc TIMEOUT 60)
if(NOT rc EQUAL 3)
  message(FATAL_ERROR "hardware scan: exit ${rc}, expected 3 (aborted); stdout: ${out} stderr: ${err}")
endif()
file(READ "${WORK}/out/summary.json" summary)
string(JSON aborted GET "${summary}" safety aborted)
string(JSON commands GET "${summary}" hardware velocity_commands)
string(JSON steps GET "${summary}" hardware control_steps)
string(JSON fresh GET "${summary}" hardware fresh_reports)
string(JSON failure GET "${summary}" hardware failure)
string(JSON n_events LENGTH "${summary}" safety events)
string(JSON cause GET "${summary}" safety events 0 cause)
if(NOT aborted OR commands LESS 100 OR NOT failure STREQUAL "" OR n_events LESS 1)
  message(FATAL_ERROR "hardware scan summary: aborted ${aborted}, ${commands} commands, failure '${failure}', ${n_events} events")
endif()
# The first fault is joint_speed; on a heavily loaded machine a stream watchdog
# (joint_stream, force_stream: the default 3-period thresholds) may fire first.
set(fault "")
math(EXPR last "${n_events} - 1")
foreach(i RANGE ${last})
  string(JSON c GET "${summary}" safety events ${i} cause)
  if(fault STREQUAL "" AND NOT c MATCHES "^notice")
    set(fault "${c}")
  endif()
endforeach()
if(NOT fault MATCHES "^(joint_speed|joint_stream|force_stream)")
  message(FATAL_ERROR "hardware scan: unexpected first fault '${fault}'")
endif()
set(cause "${fault}")
message(STATUS "hardware scan: ${commands} commands in ${steps} steps (${fresh} fresh reports); first fault: ${cause}")

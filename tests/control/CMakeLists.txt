# tests of the control stage
sonospine_add_test(test_controller SOURCES test_controller.cpp test_inverse_dynamics_qp.cpp LIBS sonospine::control)
sonospine_add_test(test_qp_solver SOURCES test_qp_solver.cpp LIBS sonospine::qp)
sonospine_add_test(test_force_loop_adaptation SOURCES test_breathing_estimator.cpp test_normal_tracking_shaping.cpp test_oscillation_monitor.cpp test_stiffness_dither.cpp
                   LIBS sonospine::control)
sonospine_add_test(test_contact_force_observer SOURCES test_contact_force_observer.cpp LIBS sonospine::control sonospine::sim)
if(TARGET sonospine)
  # sonospine qp: a known solution, an infeasible problem, malformed input (exit code 2).
  add_test(NAME cmd_qp COMMAND ${CMAKE_COMMAND} -DBIN=$<TARGET_FILE:sonospine> -DWORK=${CMAKE_CURRENT_BINARY_DIR}/cmd_qp
                               -P ${CMAKE_CURRENT_SOURCE_DIR}/check_cmd_qp.cmake)
endif()

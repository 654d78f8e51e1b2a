# control stage: targets are added here.

# Dense QP solver (Goldfarb-Idnani) and the enumeration baseline; depend on Eigen only.
add_library(sonospine_control_qp qp_solver.cpp qp_enumeration.cpp)
add_library(sonospine::qp ALIAS sonospine_control_qp)
target_include_directories(sonospine_control_qp PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_control_qp PUBLIC Eigen3::Eigen PRIVATE sonospine_warnings)

# Outer loop, inverse-dynamics QP, actuation modes and the control step.
add_library(sonospine_control outer_loop.cpp task_rows.cpp inverse_dynamics_qp.cpp actuation.cpp controller.cpp supervisor.cpp
            contact_force_observer.cpp breathing_estimator.cpp oscillation_monitor.cpp stiffness_dither.cpp)
add_library(sonospine::control ALIAS sonospine_control)
target_include_directories(sonospine_control PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_control PUBLIC sonospine::qp sonospine::robot sonospine::math PRIVATE sonospine_warnings)

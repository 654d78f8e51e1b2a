# control stage: targets are added here.

# Dense QP solver (Goldfarb-Idnani); depends on Eigen only.
add_library(sonospine_control_qp qp_solver.cpp)
add_library(sonospine::qp ALIAS sonospine_control_qp)
target_include_directories(sonospine_control_qp PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_control_qp PUBLIC Eigen3::Eigen PRIVATE sonospine_warnings)

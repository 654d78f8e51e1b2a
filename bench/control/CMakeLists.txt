add_executable(sonospine_bench_qp bench_qp.cpp)
target_link_libraries(sonospine_bench_qp PRIVATE sonospine::qp benchmark::benchmark benchmark::benchmark_main sonospine_warnings)

# One whole control step, with baselines in the same run.
add_executable(sonospine_bench_controller bench_controller.cpp)
target_link_libraries(sonospine_bench_controller PRIVATE sonospine::control benchmark::benchmark benchmark::benchmark_main sonospine_warnings)

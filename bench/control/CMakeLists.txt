add_executable(sonospine_bench_qp bench_qp.cpp)
target_link_libraries(sonospine_bench_qp PRIVATE sonospine::qp benchmark::benchmark benchmark::benchmark_main sonospine_warnings)

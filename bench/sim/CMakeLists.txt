add_executable(sonospine_bench_sim bench_twin.cpp)
target_link_libraries(sonospine_bench_sim PRIVATE sonospine::sim benchmark::benchmark benchmark::benchmark_main sonospine_warnings)

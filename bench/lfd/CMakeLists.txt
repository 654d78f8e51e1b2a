add_executable(sonospine_bench_lfd bench_lfd.cpp)
target_link_libraries(sonospine_bench_lfd PRIVATE sonospine::lfd benchmark::benchmark benchmark::benchmark_main sonospine_warnings)

add_executable(sonospine_bench_ultrasound bench_ultrasound.cpp)
target_link_libraries(sonospine_bench_ultrasound PRIVATE sonospine::ultrasound sonospine::detector benchmark::benchmark
                      benchmark::benchmark_main sonospine_warnings)

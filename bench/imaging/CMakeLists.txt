add_executable(sonospine_bench_imaging bench_reconstruction.cpp)
target_link_libraries(sonospine_bench_imaging PRIVATE sonospine::imaging sonospine::io benchmark::benchmark
                      benchmark::benchmark_main sonospine_warnings)

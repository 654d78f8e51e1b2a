# trial stage: virtual-patient populations and in-silico trials over many scans.
find_package(yaml-cpp REQUIRED)
add_library(sonospine_trial population.cpp manifest.cpp trial_plan.cpp run_status.cpp trial_results.cpp local_pool.cpp
                            slurm_backend.cpp trial_report.cpp)
add_library(sonospine::trial ALIAS sonospine_trial)
target_include_directories(sonospine_trial PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_trial PUBLIC sonospine::sim nlohmann_json::nlohmann_json
                                      PRIVATE sonospine::scan sonospine::io yaml-cpp sonospine_warnings)

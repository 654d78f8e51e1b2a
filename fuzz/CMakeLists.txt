# libFuzzer targets, one per parser (docs/safety.md "Fuzzing"). Configured by
# the `fuzz` preset (clang, SONOSPINE_FUZZ=ON): the project's libraries are
# built with -fsanitize=fuzzer-no-link,address,undefined (coverage and
# sanitizers on the parsers), each target links -fsanitize=fuzzer.
# Run them with scripts/run-fuzzers.sh SECONDS; seeds are in corpus/<target>/.
find_package(CLI11 REQUIRED)

add_custom_target(fuzzers)

function(sonospine_add_fuzzer name)
  cmake_parse_arguments(F "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${F_SOURCES})
  target_link_libraries(${name} PRIVATE ${F_LIBS} sonospine_warnings)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  add_dependencies(fuzzers ${name})
endfunction()

sonospine_add_fuzzer(fuzz_subject_yaml SOURCES fuzz_subject_yaml.cpp LIBS sonospine::sim)
# The `sonospine qp` JSON parser lives in the command's source file (anonymous
# namespace): the target compiles that file and calls it directly.
sonospine_add_fuzzer(fuzz_qp_json SOURCES fuzz_qp_json.cpp LIBS sonospine::qp sonospine::input CLI11::CLI11 nlohmann_json::nlohmann_json)
target_include_directories(fuzz_qp_json PRIVATE ${PROJECT_SOURCE_DIR}/apps)
sonospine_add_fuzzer(fuzz_sequence_file SOURCES fuzz_sequence_file.cpp LIBS sonospine::io)
sonospine_add_fuzzer(fuzz_volume_file SOURCES fuzz_volume_file.cpp LIBS sonospine::io)
sonospine_add_fuzzer(fuzz_plus_config SOURCES fuzz_plus_config.cpp LIBS sonospine::io)
sonospine_add_fuzzer(fuzz_demo_csv SOURCES fuzz_demo_csv.cpp LIBS sonospine::lfd)
sonospine_add_fuzzer(fuzz_impedance_json SOURCES fuzz_impedance_json.cpp LIBS sonospine::lfd)
sonospine_add_fuzzer(fuzz_onnx_model SOURCES fuzz_onnx_model.cpp LIBS sonospine::detector)
# The point cloud readers and the camera pose parser are in the scan library,
# whose other parts (control, imaging, the hardware and stream back-ends) they
# do not use: these targets compile cloud_input.cpp, and scan_path.cpp that it
# calls, directly.
find_package(PCL 1.12 REQUIRED COMPONENTS common io)
foreach(target fuzz_cloud_file fuzz_camera_pose)
  sonospine_add_fuzzer(${target} SOURCES ${target}.cpp ${PROJECT_SOURCE_DIR}/src/sonospine/scan/cloud_input.cpp
                       ${PROJECT_SOURCE_DIR}/src/sonospine/scan/scan_path.cpp
                       LIBS sonospine::sim sonospine::perception nlohmann_json::nlohmann_json ${PCL_LIBRARIES})
  target_include_directories(${target} SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
endforeach()

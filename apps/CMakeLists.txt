find_package(CLI11 REQUIRED)
# One file per command; commands.hpp lists them.
add_executable(sonospine main.cpp cli_checks.cpp stop_signals.cpp cmd_model.cpp cmd_learn.cpp cmd_reconstruct.cpp cmd_measure.cpp)
target_link_libraries(sonospine PRIVATE sonospine::imaging sonospine::io sonospine::input sonospine::robot sonospine::lfd CLI11::CLI11 nlohmann_json::nlohmann_json sonospine_warnings)
# sonospine qp: the control stage's QP solver on a JSON problem.
target_sources(sonospine PRIVATE cmd_qp.cpp)
target_link_libraries(sonospine PRIVATE sonospine::qp)
# sonospine scan: the closed-loop scan on the twin.
target_sources(sonospine PRIVATE cmd_scan.cpp)
target_link_libraries(sonospine PRIVATE sonospine::scan sonospine::stream)
# sonospine ft300 and xarm: hardware bring-up against the real devices (or tools/emulators).
target_sources(sonospine PRIVATE cmd_ft300.cpp cmd_xarm.cpp)
target_link_libraries(sonospine PRIVATE sonospine::hardware)
# sonospine subjects: the twin's virtual subjects and their ground truth.
target_sources(sonospine PRIVATE cmd_subjects.cpp)
target_link_libraries(sonospine PRIVATE sonospine::sim)
# sonospine synth-us and detect: simulated B-mode frames, spinous-process detection.
target_sources(sonospine PRIVATE cmd_synth_us.cpp cmd_detect.cpp)
target_link_libraries(sonospine PRIVATE sonospine::ultrasound sonospine::detector opencv_imgcodecs)
# sonospine demos: scripted expert demonstrations for sonospine learn.
target_sources(sonospine PRIVATE cmd_demos.cpp)
target_link_libraries(sonospine PRIVATE sonospine::demos)
# sonospine bench: every stage timed in-process against a baseline (bench/README.md).
target_sources(sonospine PRIVATE cmd_bench.cpp)
target_link_libraries(sonospine PRIVATE sonospine::scan mujoco::mujoco)
# sonospine population and trial: virtual patients and in-silico trials over many scans.
target_sources(sonospine PRIVATE cmd_population.cpp cmd_trial.cpp)
target_link_libraries(sonospine PRIVATE sonospine::trial)

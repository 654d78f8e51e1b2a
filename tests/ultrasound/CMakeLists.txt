# B-mode simulator and spinous-process detectors (docs/ultrasound.md).
sonospine_add_test(test_ultrasound
  SOURCES test_ultrasound_simulator.cpp test_spinous_detector.cpp
  LIBS sonospine::ultrasound sonospine::detector)
# `sonospine synth-us` and `sonospine detect` end to end, when the command-line tool is part of the build.
if(TARGET sonospine)
  sonospine_add_test(test_detect_cli SOURCES test_detect_cli.cpp LIBS nlohmann_json::nlohmann_json)
  target_compile_definitions(test_detect_cli PRIVATE SONOSPINE_APP="$<TARGET_FILE:sonospine>")
  add_dependencies(test_detect_cli sonospine)
endif()
# The frame geometry shared by the simulator, the detectors, tracked frames and the OpenIGTLink server.
sonospine_add_test(test_frame_geometry SOURCES test_frame_geometry.cpp
  LIBS sonospine::ultrasound sonospine::detector sonospine::imaging sonospine::stream)

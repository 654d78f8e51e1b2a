# B-mode simulator and spinous-process detectors (docs/ultrasound.md).
sonospine_add_test(test_ultrasound
  SOURCES test_ultrasound_simulator.cpp test_spinous_detector.cpp
  LIBS sonospine::ultrasound sonospine::detector)

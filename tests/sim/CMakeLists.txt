# tests of the sim stage
sonospine_add_test(test_sim
  SOURCES test_subject.cpp test_anatomy.cpp test_tissue.cpp test_twin.cpp
  LIBS sonospine::sim)
sonospine_add_test(test_expert_demos SOURCES test_expert_demos.cpp LIBS sonospine::demos)

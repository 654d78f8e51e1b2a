# tests of the lfd stage
sonospine_add_test(test_lfd
  SOURCES test_demonstration.cpp test_orientation.cpp test_gmm.cpp test_gmr.cpp test_schedule.cpp test_learn.cpp test_lfd_hostile.cpp
  LIBS sonospine::lfd nlohmann_json::nlohmann_json)
# `sonospine learn` end to end, when the command-line tool is part of the build.
if(TARGET sonospine)
  sonospine_add_test(test_lfd_cli SOURCES test_learn_cli.cpp LIBS sonospine::lfd)
  target_compile_definitions(test_lfd_cli PRIVATE SONOSPINE_APP="$<TARGET_FILE:sonospine>")
  add_dependencies(test_lfd_cli sonospine)
endif()

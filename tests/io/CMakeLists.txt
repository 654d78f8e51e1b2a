# tests of the io stage
find_package(ZLIB REQUIRED)
sonospine_add_test(test_io SOURCES test_atomic_file.cpp test_sequence_file.cpp test_volume_file.cpp test_pipeline.cpp test_hostile_input.cpp test_plus_config.cpp LIBS sonospine::io ZLIB::ZLIB)
# The command-line tool on hostile files and option values, when it is part of the build.
if(TARGET sonospine)
  sonospine_add_test(test_io_hostile_cli SOURCES test_hostile_cli.cpp LIBS sonospine::io ZLIB::ZLIB)
  target_compile_definitions(test_io_hostile_cli PRIVATE SONOSPINE_APP="$<TARGET_FILE:sonospine>")
  add_dependencies(test_io_hostile_cli sonospine)
endif()

# tests of the io stage
find_package(ZLIB REQUIRED)
sonospine_add_test(test_io SOURCES test_sequence_file.cpp test_volume_file.cpp test_pipeline.cpp test_hostile_input.cpp LIBS sonospine::io ZLIB::ZLIB)

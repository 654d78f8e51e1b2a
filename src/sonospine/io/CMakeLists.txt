# io stage: file formats (PLUS sequence metafile and configuration, MetaImage and NRRD volumes).
find_package(ZLIB REQUIRED)
find_package(tinyxml2 CONFIG REQUIRED)
# Opening a possibly hostile input file (input_file.hpp): no dependencies, so
# every stage's readers can use it.
add_library(sonospine_input input_file.cpp)
add_library(sonospine::input ALIAS sonospine_input)
target_include_directories(sonospine_input PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_input PRIVATE sonospine_warnings)
add_library(sonospine_io metaio.cpp sequence_file.cpp volume_file.cpp atomic_file.cpp plus_config.cpp)
add_library(sonospine::io ALIAS sonospine_io)
target_include_directories(sonospine_io PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_io PUBLIC sonospine::imaging sonospine::input Eigen3::Eigen PRIVATE ZLIB::ZLIB tinyxml2::tinyxml2 sonospine_warnings)

# io stage: file formats (PLUS sequence metafile, MetaImage and NRRD volumes).
find_package(ZLIB REQUIRED)
add_library(sonospine_io metaio.cpp sequence_file.cpp volume_file.cpp)
add_library(sonospine::io ALIAS sonospine_io)
target_include_directories(sonospine_io PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_io PUBLIC sonospine::imaging Eigen3::Eigen PRIVATE ZLIB::ZLIB sonospine_warnings)

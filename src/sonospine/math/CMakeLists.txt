add_library(sonospine_math so3.cpp)
add_library(sonospine::math ALIAS sonospine_math)
target_include_directories(sonospine_math PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_math PUBLIC Eigen3::Eigen PRIVATE sonospine_warnings)

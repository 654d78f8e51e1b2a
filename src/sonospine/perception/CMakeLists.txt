# perception stage: back surface from point clouds, spinous-process detection.
find_package(PCL 1.12 REQUIRED COMPONENTS common search kdtree features filters io)
add_library(sonospine_perception back_surface.cpp)
add_library(sonospine::perception ALIAS sonospine_perception)
target_include_directories(sonospine_perception PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_include_directories(sonospine_perception SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_link_libraries(sonospine_perception PUBLIC Eigen3::Eigen PRIVATE ${PCL_LIBRARIES} sonospine_warnings)

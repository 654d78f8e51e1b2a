# stream stage: live OpenIGTLink output (IMAGE + TRANSFORM) of a scan.
find_package(OpenIGTLink REQUIRED PATHS /usr/lib/openigtlink)
find_package(Threads REQUIRED)
add_library(sonospine_stream igtl_server.cpp igtl_client.cpp igtl_once.cpp)
add_library(sonospine::stream ALIAS sonospine_stream)
target_include_directories(sonospine_stream PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_include_directories(sonospine_stream SYSTEM PUBLIC ${OpenIGTLink_INCLUDE_DIRS})
target_link_directories(sonospine_stream PUBLIC ${OpenIGTLink_LIBRARY_DIRS})
target_link_libraries(sonospine_stream PUBLIC sonospine::bmode_geometry Eigen3::Eigen ${OpenIGTLink_LIBRARIES} Threads::Threads PRIVATE sonospine_warnings)

# perception stage: back surface from point clouds, spinous-process detection.
find_package(PCL 1.12 REQUIRED COMPONENTS common search kdtree features filters io)
add_library(sonospine_perception back_surface.cpp)
add_library(sonospine::perception ALIAS sonospine_perception)
target_include_directories(sonospine_perception PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_include_directories(sonospine_perception SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_link_libraries(sonospine_perception PUBLIC Eigen3::Eigen PRIVATE ${PCL_LIBRARIES} sonospine_warnings)

# Spinous-process detection in B-mode frames (docs/ultrasound.md): ONNX heatmap network and classical baseline.
find_package(OpenCV REQUIRED COMPONENTS core imgproc dnn)
add_library(sonospine_detector spinous_detector.cpp)
add_library(sonospine::detector ALIAS sonospine_detector)
target_include_directories(sonospine_detector PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_compile_definitions(sonospine_detector PRIVATE SONOSPINE_MODEL_DIR="${SONOSPINE_MODEL_DIR}")
target_link_libraries(sonospine_detector PUBLIC sonospine::bmode_geometry opencv_core opencv_dnn opencv_imgproc
                      PRIVATE nlohmann_json::nlohmann_json sonospine_warnings)

# sim stage: the digital twin (subjects, anatomy, tissue contact, sensors, MuJoCo scene).
add_library(sonospine_sim
  subject.cpp curve1d.cpp bone.cpp cobb.cpp anatomy.cpp surface.cpp ground_truth.cpp
  tissue.cpp ft_sensor.cpp depth_camera.cpp ik.cpp twin.cpp)
add_library(sonospine::sim ALIAS sonospine_sim)
target_include_directories(sonospine_sim PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_sim
  PUBLIC sonospine::robot sonospine::math mujoco::mujoco Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE yaml-cpp sonospine_warnings)

# B-mode ultrasound simulator (docs/ultrasound.md).
find_package(OpenCV REQUIRED COMPONENTS core imgproc)
add_library(sonospine_ultrasound ultrasound_simulator.cpp)
add_library(sonospine::ultrasound ALIAS sonospine_ultrasound)
target_include_directories(sonospine_ultrasound PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_ultrasound PUBLIC sonospine::sim sonospine::bmode_geometry opencv_core opencv_imgproc PRIVATE sonospine_warnings)

# Scripted expert demonstrations on a subject's anatomy (for sonospine demos / learn).
add_library(sonospine_demos expert_demos.cpp)
add_library(sonospine::demos ALIAS sonospine_demos)
target_link_libraries(sonospine_demos PUBLIC sonospine::sim sonospine::lfd PRIVATE sonospine_warnings)

# sim stage: the digital twin (subjects, anatomy, tissue contact, sensors, MuJoCo scene).
add_library(sonospine_sim
  subject.cpp curve1d.cpp bone.cpp cobb.cpp anatomy.cpp surface.cpp ground_truth.cpp
  tissue.cpp ft_sensor.cpp depth_camera.cpp ik.cpp twin.cpp)
add_library(sonospine::sim ALIAS sonospine_sim)
target_include_directories(sonospine_sim PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_sim
  PUBLIC sonospine::robot sonospine::math mujoco::mujoco Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE yaml-cpp sonospine_warnings)

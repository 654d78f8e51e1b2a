add_library(sonospine_robot robot_model.cpp tool_load.cpp)
add_library(sonospine::robot ALIAS sonospine_robot)
target_include_directories(sonospine_robot PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_robot PUBLIC sonospine::math mujoco::mujoco Eigen3::Eigen PRIVATE sonospine_warnings)
target_compile_definitions(sonospine_robot PUBLIC SONOSPINE_MODEL_DIR="${SONOSPINE_MODEL_DIR}")

# Hardware back-ends: xArm controller TCP client and Robotiq FT300 (libmodbus).
# See docs/hardware.md.
find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBMODBUS REQUIRED IMPORTED_TARGET libmodbus)
add_library(sonospine_hardware xarm_protocol.cpp xarm_net.cpp xarm_client.cpp ft300_protocol.cpp ft300.cpp)
add_library(sonospine::hardware ALIAS sonospine_hardware)
target_include_directories(sonospine_hardware PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_hardware PUBLIC sonospine::robot Eigen3::Eigen Threads::Threads
                      PRIVATE PkgConfig::LIBMODBUS sonospine_warnings)

find_package(CLI11 REQUIRED)
# One file per command; commands.hpp lists them.
add_executable(sonospine main.cpp cmd_model.cpp cmd_learn.cpp)
target_link_libraries(sonospine PRIVATE sonospine::robot sonospine::lfd CLI11::CLI11 nlohmann_json::nlohmann_json sonospine_warnings)

# Protocol emulators of the xArm controller and the Robotiq FT 300, used by
# tests/hardware and for bring-up without the devices. They depend on nothing
# from src/ on purpose: they are written from the vendors' documentation so the
# tests check the clients against an independent implementation.
find_package(Threads REQUIRED)
add_library(sonospine_emulators STATIC xarm_emulator.cpp ft300_emulator.cpp run_child.cpp)
add_library(sonospine::emulators ALIAS sonospine_emulators)
target_include_directories(sonospine_emulators PUBLIC ${PROJECT_SOURCE_DIR}/tools)
target_link_libraries(sonospine_emulators PUBLIC Threads::Threads PRIVATE util sonospine_warnings)

# The programs parse their options with CLI11, as the sonospine tool does (bad values exit 2).
find_package(CLI11 REQUIRED)
add_executable(xarm_emulator xarm_emulator_main.cpp)
target_link_libraries(xarm_emulator PRIVATE sonospine::emulators CLI11::CLI11 sonospine_warnings)
add_executable(ft300_emulator ft300_emulator_main.cpp)
target_link_libraries(ft300_emulator PRIVATE sonospine::emulators CLI11::CLI11 sonospine_warnings)

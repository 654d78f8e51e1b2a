cmake_minimum_required(VERSION 3.25)
# C is required by PCL's CMake configuration.
project(sonospine VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(SONOSPINE_SANITIZE "Build with AddressSanitizer and UBSan" OFF)
option(SONOSPINE_BUILD_APPS "Build the sonospine command-line tool" ON)
option(SONOSPINE_BUILD_BENCH "Build the benchmarks" ON)
option(SONOSPINE_CORE_ONLY "Build only the core libraries and their tests (sanitizer job)" OFF)
option(SONOSPINE_FUZZ "Build the libFuzzer targets in fuzz/ (clang only; preset fuzz)" OFF)
if(SONOSPINE_FUZZ AND NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "SONOSPINE_FUZZ needs clang (libFuzzer): use the fuzz preset")
endif()

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_C_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

# Warnings for the project's own code; third-party targets are imported, so
# their headers are system headers.
add_library(sonospine_warnings INTERFACE)
target_compile_options(sonospine_warnings INTERFACE -Wall -Wextra -Wpedantic)
if(SONOSPINE_SANITIZE)
  target_compile_options(sonospine_warnings INTERFACE -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  target_link_options(sonospine_warnings INTERFACE -fsanitize=address,undefined)
  # Eigen switches to its own over-allocating aligned malloc when it sees
  # __SANITIZE_ADDRESS__, but Debian's PCL was built with glibc's (already
  # 16-byte aligned) malloc; memory allocated inside PCL and freed here must use
  # the same scheme, so keep the glibc one.
  target_compile_definitions(sonospine_warnings INTERFACE EIGEN_MALLOC_ALREADY_ALIGNED=1)
endif()
if(SONOSPINE_FUZZ)
  # Coverage for libFuzzer and the sanitizers on every project library; the
  # fuzz targets add -fsanitize=fuzzer (the driver) at link time.
  target_compile_options(sonospine_warnings INTERFACE -fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer
                                                      -fno-sanitize-recover=undefined -g)
  target_link_options(sonospine_warnings INTERFACE -fsanitize=address,undefined)
  target_compile_definitions(sonospine_warnings INTERFACE EIGEN_MALLOC_ALREADY_ALIGNED=1)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(mujoco REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(yaml-cpp REQUIRED)

set(SONOSPINE_MODEL_DIR "${CMAKE_CURRENT_SOURCE_DIR}/models" CACHE PATH "Folder with the robot and scene models")

add_subdirectory(src/sonospine)

if(SONOSPINE_BUILD_APPS AND NOT SONOSPINE_CORE_ONLY)
  add_subdirectory(apps)
endif()

if(SONOSPINE_FUZZ)
  add_subdirectory(fuzz)
endif()

include(CTest)
if(BUILD_TESTING)
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()

if(SONOSPINE_BUILD_BENCH AND NOT SONOSPINE_CORE_ONLY)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()

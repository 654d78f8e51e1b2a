include(GoogleTest)

# sonospine_add_test(<name> SOURCES <files...> LIBS <targets...>)
function(sonospine_add_test name)
  cmake_parse_arguments(T "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main sonospine_warnings)
  target_compile_definitions(${name} PRIVATE SONOSPINE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
endfunction()

add_subdirectory(math)
add_subdirectory(robot)

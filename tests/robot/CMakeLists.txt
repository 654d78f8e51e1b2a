sonospine_add_test(test_robot SOURCES test_robot_model.cpp test_description.cpp LIBS sonospine::robot)

if(Python3_FOUND)
  # The committed URDF/MJCF must be what the generator makes from params.json.
  add_test(NAME robot_description_up_to_date
    COMMAND ${CMAKE_COMMAND} -DPYTHON=${Python3_EXECUTABLE} -DSRC=${PROJECT_SOURCE_DIR}
            -DOUT=${CMAKE_CURRENT_BINARY_DIR}/generated -P ${CMAKE_CURRENT_SOURCE_DIR}/check_generated.cmake)
endif()

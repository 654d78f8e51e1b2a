sonospine_add_test(test_perception SOURCES test_back_surface.cpp LIBS sonospine::perception)

sonospine_add_test(test_math SOURCES test_so3.cpp LIBS sonospine::math)

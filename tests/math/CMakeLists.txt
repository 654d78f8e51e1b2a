sonospine_add_test(test_math SOURCES test_so3.cpp test_min_jerk.cpp LIBS sonospine::math)

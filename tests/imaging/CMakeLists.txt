# tests of the imaging stage
sonospine_add_test(test_imaging SOURCES test_reconstruction.cpp test_plus_reconstruction.cpp test_coronal.cpp test_curve.cpp LIBS sonospine::imaging)
sonospine_add_test(test_cobb SOURCES test_cobb.cpp LIBS sonospine::imaging sonospine::sim)

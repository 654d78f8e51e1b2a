# imaging stage: tracked frames, 3D reconstruction, coronal projection, curvature.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
add_library(sonospine_imaging volume_reconstructor.cpp coronal_projector.cpp curve_measure.cpp cobb_estimate.cpp)
add_library(sonospine::imaging ALIAS sonospine_imaging)
target_include_directories(sonospine_imaging PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_imaging PUBLIC Eigen3::Eigen opencv_core opencv_imgproc opencv_imgcodecs PRIVATE sonospine_warnings)

# imaging stage: tracked frames, 3D reconstruction, coronal projection, curvature.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)

# The B-mode frame geometry (bmode_geometry.hpp, header only, no dependencies):
# the simulator, the detectors and the OpenIGTLink server use it without the rest of imaging.
add_library(sonospine_bmode_geometry INTERFACE)
add_library(sonospine::bmode_geometry ALIAS sonospine_bmode_geometry)
target_include_directories(sonospine_bmode_geometry INTERFACE ${PROJECT_SOURCE_DIR}/src)

add_library(sonospine_imaging volume_reconstructor.cpp plus_reconstruction.cpp transform_repository.cpp coronal_projector.cpp curve_measure.cpp cobb_estimate.cpp)
add_library(sonospine::imaging ALIAS sonospine_imaging)
target_include_directories(sonospine_imaging PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_imaging PUBLIC sonospine::bmode_geometry Eigen3::Eigen opencv_core opencv_imgproc opencv_imgcodecs PRIVATE sonospine_warnings)

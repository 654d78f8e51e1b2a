# lfd stage: demonstrations, GMM (EM, BIC), GMR, impedance schedule (eq. 14-18).
add_library(sonospine_lfd
  demonstration.cpp
  orientation.cpp
  gmm.cpp
  gmr.cpp
  model_selection.cpp
  impedance_schedule.cpp
  learn.cpp)
add_library(sonospine::lfd ALIAS sonospine_lfd)
target_include_directories(sonospine_lfd PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(sonospine_lfd PUBLIC sonospine::math Eigen3::Eigen nlohmann_json::nlohmann_json PRIVATE sonospine::input sonospine_warnings)

find_package(ZLIB REQUIRED)
add_library(foresight_model
  classifier_config.cc
  motion_model.cc
  recognizer.cc
  training.cc
  bundle.cc
)
add_library(foresight::model ALIAS foresight_model)
target_link_libraries(foresight_model
  PUBLIC foresight::prediction foresight::occupancy foresight::motion
  PRIVATE nlohmann_json::nlohmann_json ZLIB::ZLIB Threads::Threads)

add_library(foresight_motion
  trajectory.cc
  library.cc
  human_model.cc
  joint_set.cc
  keypoint_fit.cc
  synth.cc
)
add_library(foresight::motion ALIAS foresight_motion)
target_link_libraries(foresight_motion PUBLIC foresight::common Eigen3::Eigen
  PRIVATE nlohmann_json::nlohmann_json)

add_library(foresight_motion
  trajectory.cc
  library.cc
  human_model.cc
  synth.cc
)
add_library(foresight::motion ALIAS foresight_motion)
target_link_libraries(foresight_motion PUBLIC foresight::common Eigen3::Eigen)

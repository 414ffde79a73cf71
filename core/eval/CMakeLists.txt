add_library(foresight_eval
  evaluation.cc
  keypoint_input.cc
)
add_library(foresight::eval ALIAS foresight_eval)
target_link_libraries(foresight_eval PUBLIC foresight::model PRIVATE foresight::common)

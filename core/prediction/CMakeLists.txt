add_library(foresight_prediction
  gmm.cc
  gmr.cc
)
add_library(foresight::prediction ALIAS foresight_prediction)
target_link_libraries(foresight_prediction PUBLIC foresight::common Eigen3::Eigen)
# The human model computes the hand-displacement features.
target_link_libraries(foresight_prediction PRIVATE foresight::motion)
# Online classifier and posterior calibration.
target_sources(foresight_prediction PRIVATE classifier.cc calibration.cc)

add_library(foresight_occupancy
  grid_spec.cc
  swept_volume.cc
  occupancy_predictor.cc
  occupancy_union.cc
  octomap_export.cc
)
add_library(foresight::occupancy ALIAS foresight_occupancy)
target_link_libraries(foresight_occupancy
  PUBLIC foresight::motion foresight::common Eigen3::Eigen
  PRIVATE octomap
)

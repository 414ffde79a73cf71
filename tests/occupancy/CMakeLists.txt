# One executable for the occupancy module.
foresight_add_test(NAME occupancy_test
  SOURCES
    grid_spec_test.cc
    swept_volume_test.cc
    occupancy_predictor_test.cc
    octomap_export_test.cc
  LIBS foresight::occupancy octomap
)

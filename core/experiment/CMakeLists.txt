add_library(foresight_experiment
  experiment.cc
  report.cc
)
add_library(foresight::experiment ALIAS foresight_experiment)
target_link_libraries(foresight_experiment
  PUBLIC foresight::session foresight::model foresight::motion foresight::planning
  PRIVATE foresight::common foresight::occupancy foresight::prediction)

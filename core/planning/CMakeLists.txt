add_library(foresight_planning
  fcl_distance.cc
  geometry.cc
  interference_field.cc
  inverse_kinematics.cc
  normal_sampler.cc
  octree_file.cc
  replanner.cc
  robot_model.cc
  scene.cc
  signed_distance_field.cc
  stomp.cc
  thread_pool.cc
  trajectory_cost.cc
)
add_library(foresight::planning ALIAS foresight_planning)
# grid_spec.h of core/occupancy is header-only here: planning links no occupancy code.
target_link_libraries(foresight_planning
  PUBLIC foresight::common Eigen3::Eigen Threads::Threads
  PRIVATE fcl octomap nlohmann_json::nlohmann_json)
# Eigen allocation sites of this library consult Eigen's runtime no-malloc flag, so a test can
# forbid heap allocation around the hot loops (effective where Eigen asserts are on).
target_compile_definitions(foresight_planning PRIVATE EIGEN_RUNTIME_NO_MALLOC)

# Developer tool that computes the task goals stored in scenes/*.json (see scenes/README.md).
add_executable(planning_scene_goals tools/compute_scene_goals.cc)
target_link_libraries(planning_scene_goals PRIVATE foresight::planning)

# Developer tool that wrote tests/planning/data/pr2_fk_reference.* from the compiled-in PR2 model.
add_executable(planning_write_pr2_fk_reference tools/write_pr2_fk_reference.cc)
target_link_libraries(planning_write_pr2_fk_reference PRIVATE foresight::planning)

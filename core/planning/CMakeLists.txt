add_library(foresight_planning
  fcl_distance.cc
  geometry.cc
  interference_field.cc
  inverse_kinematics.cc
  normal_sampler.cc
  octree_file.cc
  replanner.cc
  robot_description.cc
  robot_model.cc
  scene.cc
  signed_distance_field.cc
  sphere_cover.cc
  stomp.cc
  thread_pool.cc
  time_parameterization.cc
  trajectory_cost.cc
)
add_library(foresight::planning ALIAS foresight_planning)
# grid_spec.h of core/occupancy is header-only here: planning links no occupancy code.
target_link_libraries(foresight_planning
  PUBLIC foresight::common Eigen3::Eigen Threads::Threads
  PRIVATE fcl octomap nlohmann_json::nlohmann_json urdfdom::urdfdom_model assimp::assimp)
# The robots this source tree ships (robots/), the default search path's second entry.
target_compile_definitions(foresight_planning PRIVATE
  FORESIGHT_SOURCE_ROBOTS_DIR="${PROJECT_SOURCE_DIR}/robots")
# Eigen allocation sites of this library consult Eigen's runtime no-malloc flag, so a test can
# forbid heap allocation around the hot loops (effective where Eigen asserts are on).
target_compile_definitions(foresight_planning PRIVATE EIGEN_RUNTIME_NO_MALLOC)

# Developer tool that computes the task goals stored in scenes/*.json (see scenes/README.md).
add_executable(planning_scene_goals tools/compute_scene_goals.cc)
target_link_libraries(planning_scene_goals PRIVATE foresight::planning)

# One executable for the planning module.
foresight_add_test(NAME planning_test
  SOURCES
    cost_test.cc
    ik_test.cc
    ../testing/malloc_counter.cc
    normal_sampler_test.cc
    octree_file_test.cc
    replanner_test.cc
    robot_description_test.cc
    robot_model_test.cc
    scene_test.cc
    sdf_test.cc
    sphere_cover_test.cc
    stomp_test.cc
    time_parameterization_test.cc
  LIBS foresight::planning octomap nlohmann_json::nlohmann_json Threads::Threads
)

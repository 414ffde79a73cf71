# Google Benchmark programs, one block each.

# planning_bench: one STOMP plan, one cost evaluation and one K = 2 replanning tick on the
# table-top scene (skipped with the planning module, FORESIGHT_SKIP_MODULES).
if(TARGET foresight::planning)
  add_executable(planning_bench planning_bench.cc)
  target_link_libraries(planning_bench PRIVATE foresight::planning benchmark::benchmark)
  target_compile_definitions(planning_bench PRIVATE FORESIGHT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()

# occupancy_bench: occupancy refresh per tick vs full recomputation, and swept-volume builds.
set(FORESIGHT_BENCH_DATA_DIR "${FORESIGHT_DATA_DIR}")
add_executable(occupancy_bench occupancy_bench.cc)
target_link_libraries(occupancy_bench PRIVATE foresight::occupancy benchmark::benchmark)
target_compile_definitions(occupancy_bench PRIVATE FORESIGHT_DATA_DIR="${FORESIGHT_BENCH_DATA_DIR}")

# keypoint_bench: fitting the human model to Azure Kinect keypoints, warm and cold.
add_executable(keypoint_bench keypoint_bench.cc)
target_link_libraries(keypoint_bench PRIVATE foresight::motion benchmark::benchmark)
target_include_directories(keypoint_bench PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(keypoint_bench PRIVATE FORESIGHT_DATA_DIR="${FORESIGHT_DATA_DIR}")

# classifier_bench: online classifier update per posture vs rescoring the prefix.
add_executable(classifier_bench classifier_bench.cc)
target_link_libraries(classifier_bench PRIVATE foresight::prediction foresight::model
  foresight::motion benchmark::benchmark)
target_include_directories(classifier_bench PRIVATE ${PROJECT_SOURCE_DIR})

# gmm_bench: FitGmm on every class of iros8 and rafi8 (time, exact-EM baseline, --peer for sklearn).
add_executable(gmm_bench gmm_bench.cc)
target_link_libraries(gmm_bench PRIVATE foresight::prediction foresight::motion benchmark::benchmark
  Threads::Threads)
set(FORESIGHT_GMM_BENCH_DATA "${FORESIGHT_DATA_DIR}")
get_filename_component(FORESIGHT_GMM_BENCH_PEER "${PROJECT_SOURCE_DIR}/../shared/peers/sklearn_gmm_loo.py" ABSOLUTE)
target_compile_definitions(gmm_bench PRIVATE
  FORESIGHT_DATA_DIR="${FORESIGHT_GMM_BENCH_DATA}"
  FORESIGHT_PEER_SCRIPT="${FORESIGHT_GMM_BENCH_PEER}")

# session_bench: PlanningService tick latency over gRPC loopback vs in process, and how many timed
# sessions one server holds (needs the server, FORESIGHT_BUILD_SERVER).
if(TARGET foresight::server_lib)
  add_executable(session_bench session_bench.cc)
  target_link_libraries(session_bench PRIVATE foresight::server_lib foresight::session
    foresight::model foresight::motion Threads::Threads)
  target_include_directories(session_bench PRIVATE ${PROJECT_SOURCE_DIR})
  target_compile_definitions(session_bench PRIVATE FORESIGHT_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    FORESIGHT_DATA_DIR="${FORESIGHT_BENCH_DATA_DIR}")
endif()

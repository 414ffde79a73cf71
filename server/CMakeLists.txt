# foresight-server: the gRPC services over core/. Thin: validates, converts and schedules.
find_package(spdlog CONFIG REQUIRED)
find_package(OpenSSL REQUIRED)  # certificate checks and token digests (libssl-dev, as gRPC)

add_library(foresight_server_lib
  convert.cc
  errors.cc
  keypoint_pose.cc
  log.cc
  model_service.cc
  model_store.cc
  octomap_request.cc
  occupancy_stream.cc
  planning_service.cc
  scene_store.cc
  security.cc
  server.cc
  session_clock.cc
  session_convert.cc
  session_queue.cc
  session_resume.cc
  session_settings.cc
  session_stream.cc
  training_request.cc
  worker_pool.cc
)
add_library(foresight::server_lib ALIAS foresight_server_lib)
target_include_directories(foresight_server_lib PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(foresight_server_lib
  PUBLIC foresight::proto foresight::model foresight::motion foresight::occupancy
         foresight::planning foresight::session gRPC::grpc++ spdlog::spdlog
  PRIVATE gRPC::grpc++_reflection OpenSSL::Crypto Threads::Threads)

add_executable(foresight-server main.cc)
target_link_libraries(foresight-server PRIVATE foresight::server_lib CLI11::CLI11 Threads::Threads)
# Where --scenes points by default: this source tree's scene files.
target_compile_definitions(foresight-server PRIVATE
  FORESIGHT_DEFAULT_SCENES_DIR="${PROJECT_SOURCE_DIR}/scenes")

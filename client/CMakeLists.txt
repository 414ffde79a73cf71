add_executable(foresight
  main.cc
  progress.cc
  summary.cc
  synth.cc
  train.cc
  eval.cc
)
target_include_directories(foresight PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(foresight PRIVATE foresight::model foresight::motion foresight::eval CLI11::CLI11)
# RPC subcommands (probe) when the gRPC API is built.
if(TARGET foresight::proto)
  target_sources(foresight PRIVATE probe.cc)
  target_link_libraries(foresight PRIVATE foresight::proto gRPC::grpc++)
  target_compile_definitions(foresight PRIVATE FORESIGHT_HAVE_GRPC)
endif()

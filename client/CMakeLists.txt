add_executable(foresight
  main.cc
  progress.cc
  summary.cc
  synth.cc
  train.cc
)
target_include_directories(foresight PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(foresight PRIVATE foresight::model foresight::motion CLI11::CLI11)

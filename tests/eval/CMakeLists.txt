foresight_add_test(NAME eval_test
  SOURCES eval_test.cc keypoint_input_test.cc
  LIBS foresight::eval
)
target_include_directories(eval_test PRIVATE ${PROJECT_SOURCE_DIR})

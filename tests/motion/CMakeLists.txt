# One executable for the motion module; add further test sources to the list.
set(FORESIGHT_MOTION_TEST_SOURCES
  human_model_test.cc
  joint_set_test.cc
  keypoint_fit_test.cc
  library_test.cc
  synth_test.cc
  ${PROJECT_SOURCE_DIR}/tests/testing/malloc_counter.cc
)
foresight_add_test(NAME motion_test
  SOURCES ${FORESIGHT_MOTION_TEST_SOURCES}
  LIBS foresight::motion
)

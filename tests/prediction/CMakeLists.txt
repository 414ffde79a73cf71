# One executable for the prediction module; add further test sources to the list.
set(FORESIGHT_PREDICTION_TEST_SOURCES
  gmm_test.cc
  gmm_fit_test.cc
  gmr_test.cc
  classifier_test.cc
)
foresight_add_test(NAME prediction_test
  SOURCES ${FORESIGHT_PREDICTION_TEST_SOURCES}
  LIBS foresight::prediction foresight::motion Threads::Threads
)

foresight_add_test(NAME model_test
  SOURCES model_test.cc
  LIBS foresight::model
)

foresight_add_test(NAME session_test
  SOURCES session_test.cc
  LIBS foresight::session foresight::motion
)

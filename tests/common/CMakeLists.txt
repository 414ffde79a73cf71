# One executable for the header-only utilities of core/common.
foresight_add_test(NAME common_test
  SOURCES common_test.cc confined_path_test.cc
  LIBS foresight::common
)

foresight_add_test(NAME cli_test
  SOURCES cli_test.cc
  LIBS Threads::Threads
)
target_compile_definitions(cli_test PRIVATE FORESIGHT_CLI="$<TARGET_FILE:foresight>")
add_dependencies(cli_test foresight)

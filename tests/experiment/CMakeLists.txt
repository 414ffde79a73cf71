foresight_add_test(NAME experiment_test
  SOURCES experiment_test.cc
  LIBS foresight::experiment foresight::motion
)
# The command-line checks run the real client.
target_compile_definitions(experiment_test PRIVATE FORESIGHT_CLI="$<TARGET_FILE:foresight>")
add_dependencies(experiment_test foresight)

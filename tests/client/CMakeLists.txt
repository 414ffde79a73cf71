foresight_add_test(NAME cli_test
  SOURCES cli_test.cc
  LIBS Threads::Threads
)
target_compile_definitions(cli_test PRIVATE FORESIGHT_CLI="$<TARGET_FILE:foresight>"
  FORESIGHT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(cli_test foresight)

# The replay report (report.cc + the embedded page); its Chromium test skips without chromium.
foresight_add_test(NAME report_test
  SOURCES report_test.cc
  LIBS foresight::report foresight::motion
)

# `foresight replay` against an in-process fake PlanningService (label e2e: it runs the binary).
if(TARGET foresight::proto)
  add_executable(replay_test replay_test.cc)
  target_link_libraries(replay_test PRIVATE foresight::proto foresight::planning foresight::motion
    nlohmann_json::nlohmann_json gRPC::grpc++ GTest::gtest GTest::gtest_main GTest::gmock Threads::Threads)
  target_include_directories(replay_test PRIVATE ${PROJECT_SOURCE_DIR})
  target_compile_definitions(replay_test PRIVATE
    FORESIGHT_DATA_DIR="${FORESIGHT_DATA_DIR}"
    FORESIGHT_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    FORESIGHT_CLI="$<TARGET_FILE:foresight>")
  add_dependencies(replay_test foresight)
  gtest_discover_tests(replay_test DISCOVERY_TIMEOUT 60 PROPERTIES LABELS e2e TIMEOUT 300)
endif()

# `foresight replay` against the real foresight-server (label e2e).
if(TARGET foresight-server)
  add_executable(replay_server_test replay_server_test.cc)
  target_link_libraries(replay_server_test PRIVATE foresight::proto gRPC::grpc++
    nlohmann_json::nlohmann_json GTest::gtest GTest::gtest_main GTest::gmock Threads::Threads)
  target_include_directories(replay_server_test PRIVATE ${PROJECT_SOURCE_DIR})
  target_compile_definitions(replay_server_test PRIVATE
    FORESIGHT_DATA_DIR="${FORESIGHT_DATA_DIR}"
    FORESIGHT_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    FORESIGHT_CLI="$<TARGET_FILE:foresight>"
    FORESIGHT_SERVER_BIN="$<TARGET_FILE:foresight-server>")
  add_dependencies(replay_server_test foresight foresight-server)
  gtest_discover_tests(replay_server_test DISCOVERY_TIMEOUT 60 PROPERTIES LABELS e2e TIMEOUT 600)
endif()

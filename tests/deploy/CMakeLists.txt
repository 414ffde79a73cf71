# Three foresight-server replicas behind Debian's nginx with the shipped deploy/nginx/
# configuration (label e2e; FORESIGHT_NGINX is found in tests/CMakeLists.txt).
add_executable(balancer_e2e_test balancer_e2e_test.cc)
target_link_libraries(balancer_e2e_test PRIVATE foresight::proto gRPC::grpc++
  nlohmann_json::nlohmann_json GTest::gtest GTest::gtest_main GTest::gmock Threads::Threads)
target_include_directories(balancer_e2e_test PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(balancer_e2e_test PRIVATE
  FORESIGHT_DATA_DIR="${FORESIGHT_DATA_DIR}"
  FORESIGHT_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  FORESIGHT_CLI="$<TARGET_FILE:foresight>"
  FORESIGHT_SERVER_BIN="$<TARGET_FILE:foresight-server>"
  FORESIGHT_NGINX_BIN="${FORESIGHT_NGINX}")
add_dependencies(balancer_e2e_test foresight foresight-server)
gtest_discover_tests(balancer_e2e_test DISCOVERY_TIMEOUT 60
  PROPERTIES LABELS e2e TIMEOUT 600 RUN_SERIAL TRUE)

# The server's pieces without a network (label unit, so the ASan pass covers them).
foresight_add_test(NAME server_unit_test
  SOURCES server_unit_test.cc session_stream_test.cc
  LIBS foresight::server_lib
)

# End-to-end tests against a real foresight-server process (label e2e; the ASan pass of
# scripts/test.sh runs -L unit only: ASan's quarantine grows the server's RSS, which
# FaultsE2e.ClientThatNeverReadsLeavesTheServersMemoryFlat measures).
add_executable(server_e2e_test server_e2e_test.cc)
target_link_libraries(server_e2e_test PRIVATE
  foresight::proto foresight::model foresight::motion gRPC::grpc++
  GTest::gtest GTest::gtest_main GTest::gmock Threads::Threads)
target_include_directories(server_e2e_test PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(server_e2e_test PRIVATE
  FORESIGHT_DATA_DIR="${FORESIGHT_DATA_DIR}"
  FORESIGHT_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  FORESIGHT_SERVER_BIN="$<TARGET_FILE:foresight-server>"
  FORESIGHT_CLIENT_BIN="$<TARGET_FILE:foresight>")
add_dependencies(server_e2e_test foresight-server foresight)
gtest_discover_tests(server_e2e_test DISCOVERY_TIMEOUT 60
  PROPERTIES LABELS e2e TIMEOUT 600)

# The Python client (client/python) against the real server: Debian's python3 with python3-grpcio
# and python3-protobuf (a python3 earlier on PATH, e.g. pyenv's, lacks them), and the stubs of
# the foresight_python_stubs target.
find_program(FORESIGHT_PYTHON3 python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(FORESIGHT_PYTHON3)
  execute_process(COMMAND ${FORESIGHT_PYTHON3} -c "import grpc, google.protobuf"
                  RESULT_VARIABLE _python_grpc_missing OUTPUT_QUIET ERROR_QUIET)
endif()
if(TARGET foresight_python_stubs AND FORESIGHT_PYTHON3 AND _python_grpc_missing EQUAL 0)
  add_test(NAME python_client_e2e
    COMMAND ${FORESIGHT_PYTHON3} -m unittest discover -v
            -s ${PROJECT_SOURCE_DIR}/client/python/tests)
  set_tests_properties(python_client_e2e PROPERTIES
    LABELS e2e TIMEOUT 600
    ENVIRONMENT "PYTHONPATH=${PROJECT_SOURCE_DIR}/client/python;FORESIGHT_PY_STUBS=${FORESIGHT_PYTHON_STUB_DIR};FORESIGHT_SERVER_BIN=$<TARGET_FILE:foresight-server>;FORESIGHT_NGINX_BIN=${FORESIGHT_NGINX};PYTHONDONTWRITEBYTECODE=1")
else()
  # Without them the Python client would go untested without a word: stop, as for nginx.
  message(FATAL_ERROR "python_client_e2e needs /usr/bin/python3 with python3-grpcio and "
                      "python3-protobuf, and grpc_python_plugin (scripts/install-deps.sh "
                      "installs them)")
endif()

# The Node.js client (client/node) against the real server: node and npm from PATH (Debian's
# nodejs and npm). The build installs its npm packages (package-lock.json) into
# client/node/node_modules with npm ci, once for every build tree.
find_program(FORESIGHT_NODE node)
find_program(FORESIGHT_NPM npm)
if(FORESIGHT_NODE AND FORESIGHT_NPM)
  set(_node_dir ${PROJECT_SOURCE_DIR}/client/node)
  set(_node_installed ${_node_dir}/node_modules/.package-lock.json)
  add_custom_command(
    OUTPUT ${_node_installed}
    COMMAND ${FORESIGHT_NPM} ci --prefix ${_node_dir} --no-audit --no-fund --loglevel=error
    DEPENDS ${_node_dir}/package.json ${_node_dir}/package-lock.json
    COMMENT "npm ci in client/node (@grpc/grpc-js, @grpc/proto-loader, protobufjs, @bufbuild/buf)"
    VERBATIM)
  add_custom_target(foresight_node_client ALL DEPENDS ${_node_installed})
  add_test(NAME node_client_e2e COMMAND ${FORESIGHT_NODE} --test ${_node_dir}/test/api.test.js)
  set_tests_properties(node_client_e2e PROPERTIES
    LABELS e2e TIMEOUT 600
    ENVIRONMENT "FORESIGHT_SERVER_BIN=$<TARGET_FILE:foresight-server>")
else()
  message(FATAL_ERROR "node_client_e2e needs node and npm (scripts/install-deps.sh installs "
                      "Debian's nodejs and npm)")
endif()

# End-to-end tests of PlanningService (sessions, GetOccupancy) against a real foresight-server.
add_executable(planning_e2e_test planning_e2e_test.cc)
target_link_libraries(planning_e2e_test PRIVATE
  foresight::proto foresight::model foresight::motion foresight::occupancy foresight::planning
  octomap gRPC::grpc++
  GTest::gtest GTest::gtest_main GTest::gmock Threads::Threads)
target_include_directories(planning_e2e_test PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(planning_e2e_test PRIVATE
  FORESIGHT_DATA_DIR="${FORESIGHT_DATA_DIR}"
  FORESIGHT_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  FORESIGHT_SERVER_BIN="$<TARGET_FILE:foresight-server>")
add_dependencies(planning_e2e_test foresight-server)
gtest_discover_tests(planning_e2e_test DISCOVERY_TIMEOUT 60
  PROPERTIES LABELS e2e TIMEOUT 600)

# TLS, mutual TLS and bearer tokens against a real foresight-server (certificates made by the
# openssl command in the test).
add_executable(security_e2e_test security_e2e_test.cc)
target_link_libraries(security_e2e_test PRIVATE
  foresight::proto gRPC::grpc++ GTest::gtest GTest::gtest_main GTest::gmock Threads::Threads)
target_include_directories(security_e2e_test PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(security_e2e_test PRIVATE
  FORESIGHT_DATA_DIR="${FORESIGHT_DATA_DIR}"
  FORESIGHT_SERVER_BIN="$<TARGET_FILE:foresight-server>"
  FORESIGHT_CLIENT_BIN="$<TARGET_FILE:foresight>")
add_dependencies(security_e2e_test foresight-server foresight)
gtest_discover_tests(security_e2e_test DISCOVERY_TIMEOUT 60
  PROPERTIES LABELS e2e TIMEOUT 600)

# The token table, role map and address checks without a network.
foresight_add_test(NAME security_unit_test
  SOURCES security_unit_test.cc
  LIBS foresight::server_lib
)

# SIGKILL during uploads and trainings, a full disk (a tmpfs, mounted as root), a client that
# never reads, SIGTERM with 8 sessions: against a real foresight-server.
add_executable(faults_e2e_test faults_e2e_test.cc)
target_link_libraries(faults_e2e_test PRIVATE
  foresight::proto foresight::model foresight::motion gRPC::grpc++
  GTest::gtest GTest::gtest_main GTest::gmock Threads::Threads)
target_include_directories(faults_e2e_test PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(faults_e2e_test PRIVATE
  FORESIGHT_DATA_DIR="${FORESIGHT_DATA_DIR}"
  FORESIGHT_SERVER_BIN="$<TARGET_FILE:foresight-server>")
add_dependencies(faults_e2e_test foresight-server)
gtest_discover_tests(faults_e2e_test DISCOVERY_TIMEOUT 60
  PROPERTIES LABELS e2e TIMEOUT 600)

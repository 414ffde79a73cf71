#!/usr/bin/env bash
# Runs the concurrent code's tests under ThreadSanitizer: the server's unit tests, the session and
# planning unit tests, and the end-to-end tests of a real foresight-server (server, planning,
# security and fault tests; the server process is the TSan-built one). Too slow for the test
# command's CI budget, so a script of its own; exits 1 on any data race (halt_on_error).
#   scripts/tsan.sh                      # TSAN_BUILD_DIR=... JOBS=... TESTS=regex
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
build=${TSAN_BUILD_DIR:-$root/build-tsan}
jobs=${JOBS:-$(nproc)}
tests=${TESTS:-'^(SessionSettings|CallCounter|WorkerPool|ModelStore|TrainingRequest|TokenTable|RequiredRole|PlanningSession|ReconnectTest|MultiTaskReplannerTest|StompTest|StompRobotTest|ThreadPoolTest|PlanningE2e|ServerE2e|SecurityTest|FaultsE2e)\.'}

bash scripts/install-deps.sh

echo "== ThreadSanitizer build ($build)"
# gRPC, protobuf, OctoMap and FCL come uninstrumented from Debian: races inside them are not
# seen, and their reports about our code are kept (no library-wide suppression).
cmake -S . -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DFORESIGHT_BUILD_TESTS=ON \
  -DCMAKE_CXX_FLAGS="-fsanitize=thread -fno-omit-frame-pointer" \
  -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=thread" >/dev/null
cmake --build "$build" -j"$jobs" --target foresight-server foresight server_unit_test \
  security_unit_test session_test planning_test server_e2e_test planning_e2e_test \
  security_e2e_test faults_e2e_test

echo "== tests under ThreadSanitizer"
# Each test's server process inherits these and logs a race report into its own log, which
# ends it with exit 66: the test's exit-code checks then fail.
export TSAN_OPTIONS="halt_on_error=1:exitcode=66:second_deadlock_stack=1:history_size=4"
ctest --test-dir "$build" --output-on-failure -j"$jobs" --timeout 1800 -R "$tests"
echo "== no data race found"

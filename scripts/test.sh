#!/usr/bin/env bash
# Builds Foresight from scratch and runs every test: the clang-format check, the unit tests (the
# fuzz targets' corpus replays among them), the end-to-end tests against a real server process
# and the Python and Node.js client tests in a Release build, buf lint of proto/, then every
# test once more under AddressSanitizer + UndefinedBehaviorSanitizer. Installs missing Debian
# packages first. Fuzzing itself: scripts/fuzz.sh; ThreadSanitizer: scripts/tsan.sh.
#   scripts/test.sh              # everything (what CI runs)
#   BUILD_DIR=... JOBS=... scripts/test.sh
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
jobs=${JOBS:-$(nproc)}
release=${BUILD_DIR:-$root/build}
asan=${ASAN_BUILD_DIR:-$root/build-asan}

bash scripts/install-deps.sh

echo "== clang-format check"
bash scripts/lint.sh format

echo "== Release build ($release)"
cmake -S . -B "$release" -G Ninja -DCMAKE_BUILD_TYPE=Release -DFORESIGHT_BUILD_TESTS=ON \
  -DFORESIGHT_BUILD_BENCHMARKS=ON -DFORESIGHT_WERROR=ON >/dev/null
cmake --build "$release" -j"$jobs"

echo "== Unit tests (Release)"
ctest --test-dir "$release" --output-on-failure -j"$jobs" --timeout 600

echo "== buf lint of the public API (proto/)"
if command -v npm >/dev/null; then
  bash scripts/buf-lint.sh
else
  echo "buf lint not run: npm (needed to install @bufbuild/buf) is not on this machine"
fi

echo "== All tests under ASan + UBSan ($asan)"
# Warnings are errors in the Release build above; GCC 12 adds false-positive
# -Wmaybe-uninitialized warnings inside libstdc++ under -fsanitize, so not here.
cmake -S . -B "$asan" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DFORESIGHT_BUILD_TESTS=ON \
  -DFORESIGHT_SANITIZE=ON >/dev/null
cmake --build "$asan" -j"$jobs"
ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1 \
  ctest --test-dir "$asan" --output-on-failure -j"$jobs" --timeout 900

echo "== All tests passed"

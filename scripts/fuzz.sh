#!/usr/bin/env bash
# Builds the fuzz targets of fuzz/ with Debian's clang-16 and libFuzzer (ASan + UBSan) and runs
# each for SECONDS (default 60), starting from its seed corpus fuzz/corpus/<name> and the kept
# crash inputs fuzz/regressions/<name>. New coverage-increasing inputs go to a work directory
# outside the repository; a crash stops that target, leaves its input in $FUZZ_WORK/<name>/ and
# makes the script exit 1 (copy the input to fuzz/regressions/<name>/ once fixed, so the test
# command replays it). Prints each target's executions and exec/s at the end.
#   scripts/fuzz.sh [SECONDS]            # every target
#   TARGETS="bundle scene" scripts/fuzz.sh 600
#   RUNS=1000000 scripts/fuzz.sh 3600    # each target stops after RUNS executions (or SECONDS)
#   FUZZ_BUILD_DIR=... FUZZ_WORK=... JOBS=... RSS_MB=2048
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
seconds=${1:-60}
build=${FUZZ_BUILD_DIR:-$root/build-fuzz}
work=${FUZZ_WORK:-$build/work}
jobs=${JOBS:-$(nproc)}
rss_mb=${RSS_MB:-2048}
runs=${RUNS:--1}  # -1: no execution limit, only the time limit
all_targets="motion_library keypoints bundle scene robot octree session_request train_request upload_request"
targets=${TARGETS:-$all_targets}

bash scripts/install-deps.sh --fuzz

echo "== fuzz build ($build)"
cmake -S . -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++-16 \
  -DFORESIGHT_FUZZ=ON -DFORESIGHT_BUILD_TESTS=OFF -DFORESIGHT_BUILD_BENCHMARKS=OFF >/dev/null
fuzzers=()
for t in $targets; do fuzzers+=("${t}_fuzzer"); done
cmake --build "$build" -j"$jobs" --target "${fuzzers[@]}"

export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:allocator_may_return_null=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
failed=0
summary=()
for t in $targets; do
  mkdir -p "$work/$t/corpus"
  seeds=("$root/fuzz/corpus/$t")
  [ -d "$root/fuzz/regressions/$t" ] && seeds+=("$root/fuzz/regressions/$t")
  echo "== fuzzing $t for ${seconds} s (at most $runs executions; -1: no limit)"
  log="$work/$t/fuzz.log"
  set +e
  (cd "$work/$t" && "$build/fuzz/${t}_fuzzer" -max_total_time="$seconds" -runs="$runs" \
     -rss_limit_mb="$rss_mb" -timeout=10 -print_final_stats=1 -artifact_prefix="$work/$t/" \
     corpus "${seeds[@]}") >"$log" 2>&1
  rc=$?
  set -e
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  rate=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  if [ "$rc" -ne 0 ]; then
    failed=1
    summary+=("$t: FAILED (exit $rc) after ${execs:-0} executions; see $log and $work/$t/crash-*")
    tail -40 "$log"
  else
    summary+=("$t: ${execs} executions, ${rate} exec/s, no crash")
  fi
done
echo "== fuzz summary (at most ${seconds} s per target)"
printf '%s\n' "${summary[@]}"
exit $failed

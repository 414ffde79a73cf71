#!/usr/bin/env bash
# Lint of the C++ tree: fails (exit 1) on the first class of finding, listing every file.
#   scripts/lint.sh format          # clang-format check of every tracked .h/.cc (.clang-format)
#   scripts/lint.sh format --fix    # rewrites them in place instead
#   scripts/lint.sh tidy BUILD_DIR [FILES...]   # clang-tidy (.clang-tidy checks, warnings as
#                                               # errors) over the sources BUILD_DIR compiles
set -euo pipefail
cd "$(dirname "$0")/.."

mode=${1:-}
case "$mode" in
  format)
    mapfile -t files < <(git ls-files '*.h' '*.cc')
    if [ "${2:-}" = "--fix" ]; then
      clang-format -i "${files[@]}"
      exit 0
    fi
    bad=()
    for f in "${files[@]}"; do
      if ! clang-format --dry-run -Werror "$f" >/dev/null 2>&1; then bad+=("$f"); fi
    done
    if [ ${#bad[@]} -ne 0 ]; then
      echo "lint: ${#bad[@]} file(s) not clang-format clean (fix: scripts/lint.sh format --fix):"
      printf '  %s\n' "${bad[@]}"
      exit 1
    fi
    echo "lint: ${#files[@]} files clang-format clean"
    ;;
  tidy)
    # clang-tidy with the checks of .clang-tidy, every warning an error, over every translation
    # unit of the build tree's compile_commands.json that is a tracked source (generated protobuf
    # code excluded); FILES limit it to those.
    build=${2:?usage: scripts/lint.sh tidy BUILD_DIR [FILES...]}
    shift 2
    if [ ! -f "$build/compile_commands.json" ]; then
      echo "lint: $build/compile_commands.json is missing (configure and build first)" >&2
      exit 2
    fi
    if [ $# -eq 0 ]; then
      mapfile -t files < <(python3 - "$build/compile_commands.json" <<'PY'
import json, os, subprocess, sys
tracked = set(subprocess.run(["git", "ls-files", "*.cc"], capture_output=True, text=True,
                             check=True).stdout.split())
root = os.getcwd()
seen = set()
for entry in json.load(open(sys.argv[1])):
    path = os.path.relpath(os.path.join(entry["directory"], entry["file"]), root)
    if path in tracked and path not in seen:
        seen.add(path)
        print(path)
PY
      )
    else
      files=("$@")
    fi
    jobs=${JOBS:-$(nproc)}
    log=$(mktemp)
    trap 'rm -f "$log"' EXIT
    echo "lint: clang-tidy over ${#files[@]} files, $jobs at a time"
    if ! printf '%s\n' "${files[@]}" |
        xargs -P "$jobs" -n 1 clang-tidy -p "$build" -quiet --warnings-as-errors='*' >"$log" 2>&1; then
      grep -E "(warning|error):" "$log" | sort -u
      echo "lint: clang-tidy found the problems above"
      exit 1
    fi
    echo "lint: clang-tidy clean"
    ;;
  *)
    echo "usage: scripts/lint.sh format [--fix] | tidy BUILD_DIR [FILES...]" >&2
    exit 2
    ;;
esac

#!/usr/bin/env bash
# Lint of the C++ tree: fails (exit 1) on the first class of finding, listing every file.
#   scripts/lint.sh format          # clang-format check of every tracked .h/.cc (.clang-format)
#   scripts/lint.sh format --fix    # rewrites them in place instead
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
  *)
    echo "usage: scripts/lint.sh format [--fix]" >&2
    exit 2
    ;;
esac

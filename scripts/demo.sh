#!/usr/bin/env bash
# The main job on a fresh machine: install what is missing, build, synthesize the default motion
# library, train a model on it, and print the model's summary.
#   scripts/demo.sh                  # writes everything under ./out/
#   OUT=/some/dir scripts/demo.sh
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
out=${OUT:-$root/out}
build=${BUILD_DIR:-$root/build}

bash scripts/install-deps.sh
echo "== Building (Release) in $build"
cmake -S . -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$build" -j"$(nproc)" --target foresight
fs="$build/client/foresight"

mkdir -p "$out"
echo "== Synthesizing the default motion library into $out/library"
"$fs" synth --out "$out/library" --classes 8 --per-class 25 --seed 1
echo "== Training on it"
"$fs" train --library "$out/library/compound" --out "$out/synthetic.fsb" --seed 1
echo "== Model summary"
"$fs" inspect "$out/synthetic.fsb"
echo "== Done: model bundle at $out/synthetic.fsb"

#!/usr/bin/env bash
# The main job on a fresh machine, end to end: install what is missing, build, synthesize the
# default motion library, train a model on it, start foresight-server on a free loopback port,
# replay a synthetic motion the model was not trained on (another library, another seed) through
# a planning session, write the report, stop the server and print where the report is.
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
cmake --build "$build" -j"$(nproc)" --target foresight foresight-server
fs="$build/client/foresight"
server_bin="$build/server/foresight-server"

mkdir -p "$out/models"
echo "== Synthesizing the default motion library into $out/library"
"$fs" synth --out "$out/library" --classes 8 --per-class 25 --seed 1
echo "== Training on it"
"$fs" train --library "$out/library/compound" --out "$out/models/synthetic.fsb" --seed 1
echo "== Model summary"
"$fs" inspect "$out/models/synthetic.fsb"

echo "== Synthesizing held-out motions (seed 2, never trained on) into $out/heldout"
"$fs" synth --out "$out/heldout" --classes 8 --per-class 2 --seed 2
motion="$out/heldout/raw/motion_006.csv"   # class 3, first motion

echo "== Starting foresight-server on a free loopback port"
rm -f "$out/server.port"
"$server_bin" --models "$out/models" --listen 127.0.0.1:0 --port-file "$out/server.port" \
  >"$out/server.log" 2>&1 &
server_pid=$!
stop_server() {
  if kill -0 "$server_pid" 2>/dev/null; then
    kill -TERM "$server_pid" 2>/dev/null || true
    wait "$server_pid" 2>/dev/null || true
  fi
}
trap stop_server EXIT
for _ in $(seq 1 600); do
  [ -s "$out/server.port" ] && break
  kill -0 "$server_pid" 2>/dev/null || { cat "$out/server.log"; echo "foresight-server exited" >&2; exit 1; }
  sleep 0.1
done
[ -s "$out/server.port" ] || { echo "foresight-server did not start (see $out/server.log)" >&2; exit 1; }
address="127.0.0.1:$(cat "$out/server.port")"
for _ in $(seq 1 120); do
  "$fs" probe --server "$address" --service foresight.v1.PlanningService >/dev/null 2>&1 && break
  sleep 0.5
done
echo "   serving on $address (log: $out/server.log)"

echo "== Replaying $motion through a planning session (client-ticked, deterministic)"
"$fs" replay --server "$address" --model synthetic --motion "$motion" \
  --scene "$root/scenes/pr2_two_cups.json" --speed max --seed 1 --out "$out/replay"

echo "== Stopping the server"
stop_server
trap - EXIT
echo "== Done: model bundle at $out/models/synthetic.fsb"
echo "   ticks:   $out/replay/ticks.jsonl"
echo "   summary: $out/replay/summary.json"
echo "   report:  $out/replay/report.html (open it in a browser: file://$out/replay/report.html)"

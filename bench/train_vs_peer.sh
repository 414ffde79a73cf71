#!/usr/bin/env bash
# Measures, in one run, the whole `foresight train` (load, fit 8 classes x 20 components, GMR,
# swept volumes, write the bundle) against the peer's fit (scikit-learn GaussianMixture, the
# paper's method: ../shared/peers/sklearn_gmm_loo.py --fit-only) on the real libraries, and
# prints the speed ratio and both mean log-likelihoods per posture.
#   bench/train_vs_peer.sh [BUILD_DIR]      (needs Debian's python3-sklearn: scripts/install-deps.sh --bench)
set -euo pipefail
cd "$(dirname "$0")/.."
build=${1:-build}
data=../shared/data/mainprice2013
peer=../shared/peers/sklearn_gmm_loo.py
fs="$build/client/foresight"
[ -x "$fs" ] || { echo "no $fs: build first" >&2; exit 1; }
[ -d "$data" ] || { echo "no recordings at $data" >&2; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

now() { date +%s.%N; }
median() { sort -g | awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR+1)/2] : (a[NR/2] + a[NR/2+1]) / 2}'; }

printf '%-8s %14s %14s %9s %12s %12s %12s\n' library peer_fit_s train_s speedup peer_meanLL ours_meanLL ours_floor1e-4
for lib in rafi8 iros8; do
  peer_out=$(/usr/bin/python3 "$peer" "$data/$lib" --fit-only 2>/dev/null)
  peer_s=$(echo "$peer_out" | sed -n 's/^fit [0-9]* classes: \([0-9.]*\) s.*/\1/p')
  peer_ll=$(echo "$peer_out" | sed -n 's/.*mean log-likelihood per posture \([-0-9.]*\).*/\1/p')
  runs=()
  for r in 1 2 3 4 5; do
    t0=$(now); "$fs" train --library "$data/$lib" --out "$tmp/m.fsb" --seed 1 >"$tmp/out.txt" 2>/dev/null; t1=$(now)
    runs+=("$(echo "$t1 - $t0" | bc -l)")
  done
  ours_s=$(printf '%s\n' "${runs[@]}" | median)
  ours_ll=$(awk '$1 ~ /^class_/ {s += $7; n++} END {printf "%.3f", s / n}' "$tmp/out.txt")
  "$fs" train --library "$data/$lib" --out "$tmp/m4.fsb" --seed 1 --covariance-floor 1e-4 >"$tmp/out4.txt" 2>/dev/null
  ours4_ll=$(awk '$1 ~ /^class_/ {s += $7; n++} END {printf "%.3f", s / n}' "$tmp/out4.txt")
  printf '%-8s %14.3f %14.3f %8.1fx %12s %12s %12s\n' "$lib" "$peer_s" "$ours_s" \
    "$(echo "$peer_s / $ours_s" | bc -l)" "$peer_ll" "$ours_ll" "$ours4_ll"
done

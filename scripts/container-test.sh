#!/usr/bin/env bash
# Builds the container images with podman and tests them end to end:
#   1. one replica: health probe, a replay of one motion, SIGTERM -> exit 0;
#   2. deploy/compose.yaml (three replicas on one models volume behind nginx): the same replay
#      through the balancer;
#   3. `podman kube play` of deploy/kubernetes/ (models volume claim + Deployment): probe and
#      replay, then `podman kube down`.
# Not part of scripts/test.sh: building the image compiles the whole server (about 18 minutes on
# 2 cores). Installs podman, buildah, runc and podman-compose from Debian when missing.
#   scripts/container-test.sh                 # build the images, then test
#   SKIP_BUILD=1 scripts/container-test.sh    # test images built before
# Needs the debian:bookworm and debian:bookworm-slim images: from a registry, or built from
# Debian's packages with debootstrap when no registry can be reached (BASE_IMAGES=debootstrap).
# CONTAINERS_CONF is honoured (e.g. a file raising default_ulimits where podman's defaults fail).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
port=${PORT:-50061}    # host port of the single replica and of the balancer
image=localhost/foresight:latest
nginx_image=localhost/foresight-nginx:latest
project=foresight-ctest
work=$(mktemp -d)
fs=""  # the foresight client inside the image, run through `podman run`

log() { echo "== $*"; }
fail() { echo "container-test: FAILED: $*" >&2; exit 1; }

cleanup() {
  set +e
  podman rm -f fs-ctest-one >/dev/null 2>&1
  [ -f "$work/compose.yaml" ] && podman-compose -p "$project" -f "$work/compose.yaml" down -v >/dev/null 2>&1
  podman kube down "$work/kube.yaml" >/dev/null 2>&1
  podman volume rm -f foresight-models >/dev/null 2>&1
  rm -rf "$work"
}
trap cleanup EXIT

need=()
for tool in podman buildah runc podman-compose; do command -v $tool >/dev/null || need+=($tool); done
if [ ${#need[@]} -gt 0 ]; then
  log "installing ${need[*]}"
  sudo=""; [ "$(id -u)" -ne 0 ] && sudo=sudo
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${need[@]}" >/dev/null
fi

base_images() {
  if podman image exists docker.io/library/debian:bookworm-slim &&
     podman image exists docker.io/library/debian:bookworm; then return; fi
  if [ "${BASE_IMAGES:-}" != debootstrap ] && podman pull -q docker.io/library/debian:bookworm-slim \
       >/dev/null 2>&1 && podman pull -q docker.io/library/debian:bookworm >/dev/null 2>&1; then
    return
  fi
  log "building debian:bookworm{,-slim} from Debian's packages (debootstrap)"
  command -v debootstrap >/dev/null || DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap
  local mirror rootfs
  mirror=$(awk '/^URIs:/ {print $2; exit}' /etc/apt/sources.list.d/debian.sources 2>/dev/null || true)
  [ -n "$mirror" ] || mirror=$(awk '$1 == "deb" {print $2; exit}' /etc/apt/sources.list)
  rootfs="$work/rootfs"
  mkdir -p "$rootfs"
  debootstrap --variant=minbase bookworm "$rootfs" "$mirror" >/dev/null
  rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/*
  tar -C "$rootfs" -c . | podman import - docker.io/library/debian:bookworm-slim >/dev/null
  podman tag docker.io/library/debian:bookworm-slim docker.io/library/debian:bookworm
  rm -rf "$rootfs"
}

if [ -z "${SKIP_BUILD:-}" ]; then
  base_images
  log "building $image (docker/Dockerfile)"
  start=$(date +%s)
  podman build --pull=never --network=host -f docker/Dockerfile -t "$image" .
  log "image built in $(( $(date +%s) - start )) s"
  podman build --pull=never --network=host -f deploy/nginx/Containerfile -t "$nginx_image" deploy/nginx
fi

# Hosts whose kernel refuses the rlimits every container gets (some sandboxes: "error setting
# rlimit ... operation not permitted") cannot `podman run` at all; there the single-replica part
# runs through `buildah run` (which sets none) and the compose and kube parts cannot run.
podman_runs=1
if ! podman run --rm --network host --entrypoint /bin/true "$image" >/dev/null 2>&1; then
  podman_runs=0
  echo "container-test: podman cannot start containers on this host; using buildah run for the" \
       "single replica, and compose and kube play cannot be tested here" >&2
fi
run_in_image() {  # COMMAND ARGS... (the image's user, host network)
  if [ "$podman_runs" = 1 ]; then
    podman run --rm --network host --entrypoint "$1" "$image" "${@:2}"
  else
    local c
    c=$(buildah from -q --pull-never "$image")
    buildah run --network host --user 10001:10001 "$c" -- "$@"
    local rc=$?
    buildah rm "$c" >/dev/null
    return $rc
  fi
}
# The client, from the image (host network: it reaches the published ports on 127.0.0.1).
fs_run() { run_in_image /opt/foresight/bin/foresight "$@"; }
wait_serving() {  # ADDRESS LIMIT_S
  local i
  for i in $(seq 1 $(( $2 * 2 ))); do
    if fs_run probe --server "$1" --timeout 2 >/dev/null 2>&1; then return 0; fi
    sleep 0.5
  done
  return 1
}
replay() {  # ADDRESS
  # A held-out motion of the synthetic library the image's model was trained on, client-ticked.
  fs_run replay --server "$1" --model synthetic \
    --motion /opt/foresight/share/library/raw/motion_001.csv --scenes-dir /opt/foresight/share/scenes \
    --speed max --waypoints 16 --iterations 5 --out /tmp/replay --no-report --quiet
}

log "1. one replica"
server_args=(--models /var/lib/foresight/models --scenes /opt/foresight/share/scenes
             --listen "127.0.0.1:$port")
if [ "$podman_runs" = 1 ]; then
  podman run -d --name fs-ctest-one --network host "$image" "${server_args[@]}" >/dev/null
else
  run_in_image /opt/foresight/bin/foresight-server "${server_args[@]}" >"$work/one.log" 2>&1 &
  one_pid=$!
fi
one_log() { if [ "$podman_runs" = 1 ]; then podman logs fs-ctest-one; else cat "$work/one.log"; fi; }
wait_serving "127.0.0.1:$port" 60 || { one_log; fail "the replica never turned SERVING"; }
replay "127.0.0.1:$port" || { one_log; fail "replay against one replica"; }
start=$(date +%s.%N)
if [ "$podman_runs" = 1 ]; then
  podman stop --time 10 fs-ctest-one >/dev/null
  code=$(podman inspect --format '{{.State.ExitCode}}' fs-ctest-one)
  podman rm fs-ctest-one >/dev/null
else
  # buildah run does not pass SIGTERM on (it kills the container): signal the server itself,
  # the process below it named foresight-server (comm is cut to 15 characters).
  server_pid=""
  pending=("$one_pid")
  while [ -z "$server_pid" ] && [ ${#pending[@]} -gt 0 ]; do
    p=${pending[0]}; pending=("${pending[@]:1}")
    for child in $(pgrep -P "$p"); do
      [ "$(cat "/proc/$child/comm" 2>/dev/null)" = "foresight-serve" ] && server_pid=$child
      pending+=("$child")
    done
  done
  [ -n "$server_pid" ] || { one_log; fail "cannot find the server process under buildah run"; }
  kill -TERM "$server_pid"
  code=0; wait "$one_pid" || code=$?
fi
[ "$code" = 0 ] || { one_log; fail "SIGTERM exit code $code"; }
grep -q "event=shutdown_done" <(one_log) || { one_log; fail "no graceful shutdown after SIGTERM"; }
echo "SIGTERM: exit 0 after $(echo "$(date +%s.%N) - $start" | bc -l | cut -c1-5) s"
[ "$podman_runs" = 1 ] || fail "compose and kube play cannot run on this host (see above)"

log "2. compose: three replicas behind nginx"
compose="$work/compose.yaml"
sed "s/\"50051:50051\"/\"$port:50051\"/" deploy/compose.yaml > "$compose"
podman-compose -p "$project" -f "$compose" up -d >/dev/null
wait_serving "127.0.0.1:$port" 120 || {
  podman-compose -p "$project" -f "$compose" logs || true
  fail "the balancer never answered SERVING"
}
replay "127.0.0.1:$port" || fail "replay through the balancer"
podman-compose -p "$project" -f "$compose" down -v >/dev/null

log "3. podman kube play deploy/kubernetes"
# podman plays Pods, Deployments and volume claims; Services, the PodDisruptionBudget and the
# Ingress are cluster objects it has no use for. The pod publishes the gRPC port on the host.
cat deploy/kubernetes/models-pvc.yaml > "$work/kube.yaml"
echo "---" >> "$work/kube.yaml"
sed "s/containerPort: 50051/containerPort: 50051\n              hostPort: $port/" \
  deploy/kubernetes/deployment.yaml >> "$work/kube.yaml"
podman kube play "$work/kube.yaml" >/dev/null
wait_serving "127.0.0.1:$port" 120 || fail "the kube-played replica never turned SERVING"
replay "127.0.0.1:$port" || fail "replay against the kube-played replica"
podman kube down "$work/kube.yaml" >/dev/null

log "container tests passed"

#!/usr/bin/env bash
# Installs the Debian 12 packages Foresight needs to build, test and run, if any are missing.
# Idempotent and non-interactive; installs nothing from outside Debian's archive.
#   scripts/install-deps.sh            # build + test dependencies
#   scripts/install-deps.sh --bench    # also what the peer comparisons in bench/ need
#   scripts/install-deps.sh --fuzz     # also clang-16 and libFuzzer for scripts/fuzz.sh
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config git ca-certificates
  libeigen3-dev liboctomap-dev libfcl-dev
  libprotobuf-dev protobuf-compiler libgrpc++-dev libgrpc-dev protobuf-compiler-grpc grpc-proto
  libgtest-dev libgmock-dev libbenchmark-dev
  clang-format clang-tidy  # scripts/lint.sh
  libcli11-dev nlohmann-json3-dev
  # robot descriptions: URDF (TinyXML reads its vendor attributes), collision meshes
  liburdfdom-dev libtinyxml-dev libassimp-dev
  python3 python3-numpy
  libspdlog-dev python3-grpcio python3-protobuf
  chromium  # headless checks of the replay report (tests/client/report_test.cc)
  nginx-light  # the gRPC balancer of deploy/nginx, run by tests/deploy/balancer_e2e_test.cc
  openssl   # the TLS tests make their certificates with it (tests/testing/test_pki.h)
)

# npm fetches three.js for the replay report and the Node.js client's packages at build time
# (client/CMakeLists.txt, tests/server/CMakeLists.txt); node runs the Node.js client's test.
# Debian's nodejs and npm only when none is on PATH (e.g. ones from nodejs.org).
if ! command -v node >/dev/null 2>&1; then
  packages+=(nodejs)
fi
if ! command -v npm >/dev/null 2>&1; then
  packages+=(npm)
fi

if [ "${1:-}" = "--bench" ]; then
  packages+=(python3-sklearn bc)
fi
if [ "${1:-}" = "--fuzz" ]; then
  # libclang-rt-16-dev: the ASan + UBSan runtimes clang-16 links (libfuzzer-16-dev does not
  # pull them in, and without them every fuzz target fails to link).
  packages+=(clang-16 libfuzzer-16-dev libclang-rt-16-dev)
fi

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages present"
  exit 0
fi

echo "install-deps: installing ${missing[*]}"
sudo=""
if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -qq
$sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
echo "install-deps: done"

#!/usr/bin/env bash
# Lints the public API in proto/ with buf (rules in buf.yaml at the repository root: STANDARD plus
# COMMENTS, so every service, RPC, message, field, oneof and enum value must be documented).
# buf comes from npm (@bufbuild/buf ships the binary inside the package) and is installed once
# into a cache directory outside the repository.
#   scripts/buf-lint.sh                 # lint
#   scripts/buf-lint.sh breaking --against '.git#branch=main'   # any other buf subcommand
#   BUF_VERSION=1.76.0 FORESIGHT_BUF_CACHE=/path scripts/buf-lint.sh
set -euo pipefail
cd "$(dirname "$0")/.."

version=${BUF_VERSION:-1.76.0}
cache=${FORESIGHT_BUF_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/foresight-buf}
prefix="$cache/$version"
buf="$prefix/node_modules/.bin/buf"

if [ ! -x "$buf" ]; then
  command -v npm >/dev/null || { echo "buf-lint: npm is needed to install @bufbuild/buf" >&2; exit 1; }
  echo "buf-lint: installing @bufbuild/buf@$version into $prefix"
  mkdir -p "$prefix"
  npm install --prefix "$prefix" --no-audit --no-fund --loglevel=error "@bufbuild/buf@$version" >/dev/null
fi

if [ $# -eq 0 ]; then
  "$buf" lint
  echo "buf-lint: proto/ is clean ($("$buf" --version))"
else
  "$buf" "$@"
fi

#!/usr/bin/env bash
# Dawn, Chrome's WebGPU implementation, as its prebuilt Node bindings (the npm package
# `webgpu`, pinned), into .ci-node/ for scripts/dawn_check.mjs. Installs Node.js and npm
# from Debian's packages when they are missing. Re-running reuses the install.
set -euo pipefail
cd "$(dirname "$0")/.."
version=0.6.2
dir=.ci-node
if grep -qs "\"version\": \"$version\"" "$dir/node_modules/webgpu/package.json"; then exit 0; fi
if ! command -v npm >/dev/null && command -v apt-get >/dev/null; then
  sudo=""; [ "$(id -u)" = 0 ] || sudo="sudo"
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq nodejs npm >/dev/null \
    || { $sudo apt-get update -qq && DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq nodejs npm >/dev/null; }
fi
command -v npm >/dev/null || { echo "install_dawn: npm not found; install Node.js >= 18 with npm" >&2; exit 1; }
mkdir -p "$dir"
npm install --prefix "$dir" --no-audit --no-fund --loglevel=error "webgpu@$version" >/dev/null
echo "install_dawn: webgpu $version (Dawn) in $dir"

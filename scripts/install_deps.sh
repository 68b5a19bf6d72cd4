#!/usr/bin/env bash
# System packages the project needs, installed only when missing (Debian/Ubuntu):
# a Vulkan driver (Mesa lavapipe when there is no GPU driver) and a TrueType font for
# figure text. Called by scripts/test.sh and scripts/main.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! ls /usr/share/vulkan/icd.d/*.json >/dev/null 2>&1 && ! ls /etc/vulkan/icd.d/*.json >/dev/null 2>&1; then
  scripts/install_lavapipe.sh
fi
if [ -z "${ZLIK_FONT:-}" ] && [ ! -f /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ] && command -v apt-get >/dev/null; then
  sudo=""; [ "$(id -u)" = 0 ] || sudo="sudo"
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq fonts-dejavu-core >/dev/null \
    || { $sudo apt-get update -qq && DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq fonts-dejavu-core >/dev/null; }
fi

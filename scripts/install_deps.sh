#!/usr/bin/env bash
# System packages the project needs, installed only when missing (Debian/Ubuntu):
# a Vulkan driver (Mesa lavapipe when there is no GPU driver) and a TrueType font for
# figure text. Called by scripts/test.sh and scripts/main.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! ls /usr/share/vulkan/icd.d/*.json >/dev/null 2>&1 && ! ls /etc/vulkan/icd.d/*.json >/dev/null 2>&1; then
  scripts/install_lavapipe.sh
fi
apt_install() {
  command -v apt-get >/dev/null || return 0
  local sudo=""; [ "$(id -u)" = 0 ] || sudo="sudo"
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "$@" >/dev/null \
    || { $sudo apt-get update -qq && DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "$@" >/dev/null; }
}
if [ -z "${ZLIK_FONT:-}" ] && [ ! -f /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ]; then
  apt_install fonts-dejavu-core
fi
# Khronos' Vulkan validation layer: the test command runs the kernel tests once under it
# (ZLIK_VULKAN_VALIDATION=1; docs/reliability.md, "GPU").
if ! ls /usr/share/vulkan/explicit_layer.d/VkLayer_khronos_validation.json >/dev/null 2>&1; then
  apt_install vulkan-validationlayers
fi

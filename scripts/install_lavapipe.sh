#!/usr/bin/env bash
# Installs Mesa's lavapipe (a software Vulkan driver) when no Vulkan driver is present, so
# the wgpu backend and its tests run on CPU-only machines (CI, laptops).
#
#   scripts/install_lavapipe.sh                     # bookworm-backports' Mesa 25 (default)
#   ZLIK_MESA=bookworm scripts/install_lavapipe.sh  # Debian bookworm's Mesa 22.3
#
# Why Mesa 25 by default (measured here, 2-core AVX-512 Xeon, `zlik bench kernels`):
# matmul 1024^3 7.3 vs 5.3 GFLOP/s, fused attention 1.4x faster, LayerNorm 2.3 vs 1.1
# GB/s. It compiles shaders slower (the kernel tests take 3.4 s instead of 1.3 s), which
# is small next to the kernel time of any training run.
# An existing lavapipe is kept unless ZLIK_FORCE_INSTALL=1.
# Prints the ICD manifest path as its last line.
set -euo pipefail

icd_of() { ls /usr/share/vulkan/icd.d/lvp_icd*.json 2>/dev/null | head -n1; }

want=${ZLIK_MESA:-backports}
have_icd=$(icd_of || true)
if [ -n "$have_icd" ] && [ -z "${ZLIK_FORCE_INSTALL:-}" ]; then
  echo "lavapipe already installed: $have_icd"
  echo "$have_icd"
  exit 0
fi

if ! command -v apt-get >/dev/null 2>&1; then
  echo "error: no apt-get here; install Mesa's Vulkan drivers (lavapipe) with your package manager" >&2
  echo "       (e.g. 'dnf install mesa-vulkan-drivers', 'pacman -S vulkan-swrast')" >&2
  exit 1
fi
sudo=""
[ "$(id -u)" = 0 ] || sudo="sudo"
export DEBIAN_FRONTEND=noninteractive

codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")
# Backports exist for Debian releases only; elsewhere take the distribution's Mesa.
if [ "$want" = backports ] && [ "$(. /etc/os-release && echo "$ID")" = debian ]; then
  list=/etc/apt/sources.list.d/zlik-backports.list
  if [ ! -f "$list" ]; then
    echo "deb http://deb.debian.org/debian ${codename}-backports main" | $sudo tee "$list" >/dev/null
  fi
  $sudo apt-get update -qq
  $sudo apt-get install -y -qq -t "${codename}-backports" mesa-vulkan-drivers libvulkan1 >/dev/null
else
  $sudo apt-get update -qq
  $sudo apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null
fi

icd=$(icd_of || true)
if [ -z "$icd" ]; then
  echo "error: mesa-vulkan-drivers installed but no lvp_icd*.json in /usr/share/vulkan/icd.d" >&2
  exit 1
fi
echo "installed lavapipe: $(dpkg-query -W -f='${Version}' mesa-vulkan-drivers)"
echo "$icd"

#!/usr/bin/env bash
# Installs Mesa's lavapipe (a software Vulkan driver) when no Vulkan driver is present, so
# the wgpu backend and its tests run on CPU-only machines (CI, laptops).
#
#   scripts/install_lavapipe.sh            # Debian bookworm's Mesa 22.3 (the default)
#   ZLIK_MESA=backports scripts/install_lavapipe.sh   # bookworm-backports' Mesa 25.x
#
# Why 22.3 by default: our test suite compiles ~100 pipelines and is shader-compile-bound;
# Mesa 25 runs kernels 1.2-1.7x faster but compiles shaders 2-5x slower (SPEC §4).
# Prints the ICD manifest path as its last line.
set -euo pipefail

icd_of() { ls /usr/share/vulkan/icd.d/lvp_icd*.json 2>/dev/null | head -n1; }

want=${ZLIK_MESA:-bookworm}
have_icd=$(icd_of || true)
if [ -n "$have_icd" ] && [ "$want" = bookworm ] && [ -z "${ZLIK_FORCE_INSTALL:-}" ]; then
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

if [ "$want" = backports ]; then
  codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")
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

#!/usr/bin/env bash
# The test command (README, .ci/run): installs software Vulkan when no driver is present,
# prints the adapters, then runs the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."

# Mesa's WSI layer complains without a runtime dir; we are headless, any dir will do.
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
if ! ls /usr/share/vulkan/icd.d/*.json >/dev/null 2>&1 && ! ls /etc/vulkan/icd.d/*.json >/dev/null 2>&1; then
  scripts/install_lavapipe.sh
fi
cargo build --locked --tests --bins
cargo run --locked --quiet -- doctor
cargo test --locked "$@"

#!/usr/bin/env bash
# The main job (README): for now, the device report and the kernel benchmark with its
# numpy/OpenBLAS baseline. Later stages (generate, train, reproduce) replace it.
set -euo pipefail
cd "$(dirname "$0")/.."
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
scripts/install_deps.sh
# numpy is only the benchmark's baseline; a venv keeps it off the system Python.
if [ ! -x .venv/bin/python3 ] || ! .venv/bin/python3 -c "import numpy" 2>/dev/null; then
  python3 -m venv .venv && .venv/bin/pip install -q numpy
fi
cargo build --locked --release
./target/release/zlik doctor
./target/release/zlik bench kernels "$@"

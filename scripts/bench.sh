#!/usr/bin/env bash
# Kernel, model and encoder benchmarks (benches/README.md) with their baselines measured in the
# same run (numpy/OpenBLAS for matmul, in .venv/).
set -euo pipefail
cd "$(dirname "$0")/.."
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
scripts/install_deps.sh
if [ ! -x .venv/bin/python3 ] || ! .venv/bin/python3 -c "import numpy" 2>/dev/null; then
  python3 -m venv .venv && .venv/bin/pip install -q numpy
fi
cargo build --locked --release
z=./target/release/zlik
# The CPU backend (+ numpy) and a hardware GPU if there is one (`auto`); lavapipe beside them.
$z bench kernels "$@"
$z bench kernels --device lavapipe "$@" || true
for c in quick paper; do $z bench model --config "$c" --device cpu; done
$z bench model --config quick --device lavapipe --reps 2 || true
$z bench vicreg --device cpu
$z bench embed --encoder "$(scripts/fetch_minilm.sh | tail -1)"

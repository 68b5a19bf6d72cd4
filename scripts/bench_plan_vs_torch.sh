#!/usr/bin/env bash
# One planning call (K rollouts from one state, horizon T) in zlik-rs
# (`zlik bench plan`) and in eager PyTorch (python/zlik/torch_ref.py bench-plan), the
# same untrained ZLIK sizes, alternating processes, 2 threads each.
#   scripts/bench_plan_vs_torch.sh [CONFIG]   (quick or paper; needs .venv-torch)
set -euo pipefail
cd "$(dirname "$0")/.."
config=${1:-quick}
threads=${ZLIK_BENCH_THREADS:-2}
cargo build --locked --release --quiet
RAYON_NUM_THREADS=$threads ./target/release/zlik bench plan --config "$config" --device cpu --json
OMP_NUM_THREADS=$threads .venv-torch/bin/python python/zlik/torch_ref.py bench-plan --config "$config" --threads "$threads"

#!/usr/bin/env bash
# A zlik pre-training checkpoint loads strictly into python/zlik/torch_ref.py's
# TextHead and TrajectoryEncoder (num_batches_tracked included), and the text head gives
# the z_x rows `zlik embed-damage` wrote.
#   scripts/torch_vicreg_parity.sh STUDY SENTENCES
#   (e.g. runs/quick datasets/quick/sentences.safetensors: STUDY/pretrain and STUDY/z.safetensors)
# Needs .venv-torch (scripts/bench_vs_torch.sh makes it).
set -euo pipefail
cd "$(dirname "$0")/.."
study=$1 sentences=$2
.venv-torch/bin/python python/zlik/torch_ref.py vicreg-parity --checkpoint "$study/pretrain/best.safetensors" \
  --sentences "$sentences" --z "$study/z.safetensors"

#!/usr/bin/env bash
# A trained zlik checkpoint of any model kind (ZLIK, CleanTransformer,
# Monolithic, AnyCar) predicts the same as python/zlik/torch_ref.py with its weights
# loaded strictly by name (raw in, raw out: normaliser from the checkpoint's metadata).
#   scripts/torch_parity.sh RUN DATASET_SET   (e.g. runs/quick/zlik datasets/quick/test_fwd_test)
#   ZLIK_PARITY_DEVICE=lavapipe (or gpu) runs our side on the WGSL path.
# Needs .venv-py (scripts/python_test.sh builds it) and .venv-torch (bench_vs_torch.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
run=$1 set=$2
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
.venv-py/bin/python - "$run" "$set" "$tmp/io.npz" <<'PY'
import os, sys, numpy as np, zlik
run, data, out = sys.argv[1:]
m = zlik.Model.load(run, device=os.environ.get("ZLIK_PARITY_DEVICE", "cpu"))
b = next(zlik.Dataset(data).windows(H=m.history, P=m.horizon, batch_size=256, stride=7))
n = len(b["history"])
if m.uses_damage:
    z = np.stack([m.embed(d) for d in ["the rear left half-shaft is snapped", "no damage at all",
                                       "front left tyre is flat and its spring is broken"] * 86][:n])
    y = m.predict(b["history"], b["future_cmds"], z)
else:  # CleanTransformer, AnyCar: no description; the reference ignores z
    z = np.zeros((n, m.damage_dim), dtype=np.float32)
    y = m.predict(b["history"], b["future_cmds"])
np.savez(out, history=b["history"], future_cmds=b["future_cmds"], z=z, ours=y)
print(f"zlik-rs: {y.shape[0]} windows from {data}")
PY
.venv-torch/bin/python python/zlik/torch_ref.py parity --checkpoint "$run/best.safetensors" --io "$tmp/io.npz"

#!/usr/bin/env bash
# The paper-sized study's cost on this machine, per training stage (docs/experiments.md, "The paper-sized study's cost"):
# each stage of `zlik reproduce --preset paper` trains STEPS steps with the paper config
# on a generated dataset, and its measured time per step times the steps the config plans
# (batches per epoch x epochs, from the trainer's log) is the stage's projected time.
# Validation passes and early stopping are not counted (see docs/experiments.md).
#
#   bash scripts/paper_cost.sh DATA OUT [STEPS] [DEVICE]
#
# DATA: a dataset with a sentence table (`zlik reproduce --preset quick` makes one:
# datasets/quick holds the paper's training and test trials). OUT: a scratch folder.
set -euo pipefail
[ $# -ge 2 ] || { echo "usage: $0 DATA OUT [STEPS] [DEVICE]" >&2; exit 2; }
DATA=$1 OUT=$2 STEPS=${3:-20} DEVICE=${4:-cpu}
Z=${ZLIK:-target/release/zlik}
[ -x "$Z" ] || { echo "no $Z: cargo build --release first (or set ZLIK=...)" >&2; exit 1; }
[ -f "$DATA/sentences.safetensors" ] || { echo "$DATA/sentences.safetensors missing: run zlik reproduce or zlik embed first" >&2; exit 1; }
rm -rf "$OUT" && mkdir -p "$OUT"
# The paper config, logging every 5 steps so a short run gives several timed intervals,
# and validating on 256 windows (the paper config validates on all ~32,000 per epoch).
"$Z" config show paper > "$OUT/paper.toml"
sed -i -e 's/^log_every = .*/log_every = 5/' -e '/^max_val_windows = /d' \
  -e 's/^val_fraction = \(.*\)/val_fraction = \1\nmax_val_windows = 256/' "$OUT/paper.toml"
common=(--config "$OUT/paper.toml" --data "$DATA" --runs "$OUT" --max-steps "$STEPS" --device "$DEVICE")

stage() { # name, then the zlik command line
  local name=$1; shift
  RUST_LOG=info "$Z" "$@" "${common[@]}" --name "$name" > "$OUT/$name.log" 2>&1 \
    || { tail -20 "$OUT/$name.log" >&2; exit 1; }
}
stage pretrain pretrain --table "$DATA/sentences.safetensors"
"$Z" embed-damage --run "$OUT/pretrain" --table "$DATA/sentences.safetensors" --out "$OUT/z.safetensors" --device "$DEVICE" > /dev/null
for m in zlik clean monolithic monolithic-large anycar; do
  stage "$m" train --model "$m" --damage "$OUT/z.safetensors"
done
for b in 20s 5m 10m; do
  stage "anycar-ft-$b" finetune --run "$OUT/anycar" --budget "$b"
done

python3 - "$OUT" <<'EOF'
import json, re, sys, pathlib
out = pathlib.Path(sys.argv[1])
names = ["pretrain", "zlik", "clean", "monolithic", "monolithic-large", "anycar",
         "anycar-ft-20s", "anycar-ft-5m", "anycar-ft-10m"]
cfg = (out / "paper.toml").read_text()
print(f"{'stage':<18} {'s/step':>8} {'planned steps':>14} {'projected':>12}")
total = 0.0
hours = {}
for n in names:
    m = re.search(r"(\d+) batches per epoch x (\d+) epochs = (\d+) steps planned", (out / f"{n}.log").read_text())
    planned = int(m.group(3))
    rows = [json.loads(l) for l in (out / n / "metrics.jsonl").read_text().splitlines()]
    rows = [r for r in rows if r.get("kind") == "train"][1:]  # the first interval holds the warm-up
    batch = 64
    sec = sum(batch / r["samples_per_s"] for r in rows) / max(len(rows), 1)
    total += sec * planned
    h = sec * planned / 3600
    hours[n] = h
    print(f"{n:<18} {sec:8.3f} {planned:14d} {h:10.1f} h")
print(f"{'all training':<18} {'':8} {'':14} {total / 3600:10.1f} h")
(out / "hours.json").write_text(json.dumps(hours))
EOF
# The same stages as a cluster would run them (`python -m zlik.study`): 3 seeds on 1, 3
# and 8 workers like this machine, training only (eval and drive are not measured here).
ZLIK="$Z" python3 "$(dirname "$0")/cluster_projection.py" "$OUT/hours.json" 3 1 3 8

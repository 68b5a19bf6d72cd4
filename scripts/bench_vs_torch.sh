#!/usr/bin/env bash
# zlik-rs's CPU backend vs PyTorch, eager and under torch.compile (inductor), on the
# same model, same machine, same run. Each figure runs in a fresh process per
# implementation, alternating ours / eager / compiled for ROUNDS rounds; prints
# min/median/max per figure, the ratio of medians (PyTorch / ours: > 1 means we are
# faster), peak RSS (VmHWM) and compiled PyTorch's warm-up (compilation) apart.
#
#   scripts/bench_vs_torch.sh [ROUNDS] [FIGURE ...]      (default 3 rounds, all figures)
#
# torch comes from PyPI into .venv-torch/ (its Linux wheel pulls GBs of CUDA libraries,
# so this never runs in CI). Both sides use 2 threads (this machine's cores).
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-3}
shift || true
figures=("$@")
[ ${#figures[@]} -gt 0 ] || figures=(quick-train paper-train vicreg quick-predict paper-predict)
threads=${ZLIK_BENCH_THREADS:-2}

venv=.venv-torch
if ! "$venv/bin/python" -c "import torch, safetensors, numpy" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q torch numpy safetensors
fi
cargo build --locked --release --quiet
zlik=./target/release/zlik
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

# Fewer repetitions for the long figures keep a round near two minutes.
reps_of() { case "$1" in paper-train|vicreg) echo 5 ;; paper-predict) echo 30 ;; *) echo 10 ;; esac; }

for r in $(seq 1 "$rounds"); do
  for f in "${figures[@]}"; do
    n=$(reps_of "$f")
    RAYON_NUM_THREADS=$threads "$zlik" bench figure "$f" --device cpu --reps "$n" >>"$out/zlik.jsonl"
    OMP_NUM_THREADS=$threads "$venv/bin/python" python/zlik/torch_ref.py bench "$f" --reps "$n" \
      --threads "$threads" >>"$out/torch.jsonl"
    OMP_NUM_THREADS=$threads "$venv/bin/python" python/zlik/torch_ref.py bench "$f" --reps "$n" \
      --threads "$threads" --compile >>"$out/compiled.jsonl"
    echo "round $r/$rounds: $f done" >&2
  done
done

"$venv/bin/python" - "$out/zlik.jsonl" "$out/torch.jsonl" "$out/compiled.jsonl" <<'PY'
import json, statistics, sys
def load(p):
    rows = {}
    for line in open(p):
        j = json.loads(line)
        rows.setdefault(j["figure"], []).append(j)
    return rows
ours, eager, compiled = (load(p) for p in sys.argv[1:4])
print(f"{'figure':<14} {'impl':<9} {'min':>9} {'median':>9} {'max':>9}  per-round medians (s)        peak RSS  vs ours  warm-up s")
for f in ours:
    base = statistics.median(r["median_s"] for r in ours[f])
    for name, rows in (("zlik-rs", ours[f]), ("eager", eager.get(f, [])), ("compiled", compiled.get(f, []))):
        if not rows:
            continue
        meds = [r["median_s"] for r in rows]
        rss = max(r["vmhwm_kb"] for r in rows) / 1024
        warm = f"{statistics.median(r['warmup_s'] for r in rows):9.1f}" if "warmup_s" in rows[0] else ""
        print(f"{f:<14} {name:<9} {min(meds):9.4f} {statistics.median(meds):9.4f} {max(meds):9.4f}  "
              f"{' '.join(f'{m:.4f}' for m in meds):<28} {rss:7.0f} MB  {statistics.median(meds) / base:6.2f}x {warm}")
print(f"ours: {ours[next(iter(ours))][0]['impl']}; eager: {next(iter(eager.values()))[0]['impl']}; "
      f"compiled: {next(iter(compiled.values()))[0]['impl']}")
PY

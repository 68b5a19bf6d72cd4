#!/usr/bin/env bash
# One planning call (K rollouts from one state, horizon T) in zlik-rs (`zlik bench plan`)
# against PyTorch eager and under torch.compile (python/zlik/torch_ref.py bench-plan), the
# same untrained ZLIK sizes, one process per implementation, alternating for ROUNDS rounds,
# 2 threads each. Both sides time the shared-encoder call (the history encoded once for all
# K samples) and the per-sample one (the model as written).
#
#   scripts/bench_plan_vs_torch.sh [CONFIG] [ROUNDS]     (quick or paper; default quick 3)
#   ZLIK_BENCH_SAMPLES="128 1024" ZLIK_BENCH_HORIZONS="10" pick the (K, T) grid.
#
# torch comes from PyPI into .venv-torch/ (GBs of CUDA libraries: never in CI). Prints
# min/median/max of the per-round medians and the ratio of medians (PyTorch / ours).
set -euo pipefail
cd "$(dirname "$0")/.."
config=${1:-quick}
rounds=${2:-3}
threads=${ZLIK_BENCH_THREADS:-2}
read -r -a samples <<<"${ZLIK_BENCH_SAMPLES:-128 1024}"
read -r -a horizons <<<"${ZLIK_BENCH_HORIZONS:-10}"
venv=.venv-torch
if ! "$venv/bin/python" -c "import torch, safetensors, numpy" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q torch numpy safetensors
fi
cargo build --locked --release --quiet
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
join() { local IFS=,; echo "$*"; }

for r in $(seq 1 "$rounds"); do
  RAYON_NUM_THREADS=$threads ./target/release/zlik bench plan --config "$config" --device cpu --json \
    --samples "$(join "${samples[@]}")" --horizons "$(join "${horizons[@]}")" --reps 10 >>"$out/zlik.jsonl"
  for mode in "" --compile; do
    OMP_NUM_THREADS=$threads "$venv/bin/python" python/zlik/torch_ref.py bench-plan --config "$config" \
      --threads "$threads" --samples "${samples[@]}" --horizons "${horizons[@]}" --reps 10 $mode >>"$out/torch.jsonl"
  done
  echo "round $r/$rounds done" >&2
done

"$venv/bin/python" - "$out/zlik.jsonl" "$out/torch.jsonl" <<'PY'
import collections, json, statistics, sys
rows = collections.defaultdict(list)
for line in open(sys.argv[1]):
    j = json.loads(line)
    rows[("zlik-rs", "shared", j["k"], j["t"])].append(j["ms"])
    rows[("zlik-rs", "per-sample", j["k"], j["t"])].append(j["per_sample_ms"])
warm = collections.defaultdict(list)
for line in open(sys.argv[2]):
    j = json.loads(line)
    impl = "torch.compile" if j["compiled"] else "eager"
    rows[(impl, j["encoder"], j["k"], j["t"])].append(j["ms"])
    warm[(impl, j["encoder"], j["k"], j["t"])].append(j["warmup_s"])
print(f"{'impl':<14} {'encoder':<10} {'K':>5} {'T':>3} {'min':>8} {'median':>8} {'max':>8}  vs ours (shared)  warm-up s")
for key in sorted(rows, key=lambda k: (k[2], k[3], k[1], k[0])):
    impl, enc, k, t = key
    ms = rows[key]
    med = statistics.median(ms)
    ours = statistics.median(rows[("zlik-rs", "shared", k, t)])
    w = f"{statistics.median(warm[key]):.1f}" if key in warm else "-"
    print(f"{impl:<14} {enc:<10} {k:>5} {t:>3} {min(ms):8.1f} {med:8.1f} {max(ms):8.1f}  {med / ours:8.2f}x        {w}")
PY

#!/usr/bin/env bash
# The latent scenario's pilot (docs/experiments.md, "What the description buys"): every
# setting of the grid below driven by zlik-blind and the oracle alone, on draws of their
# own (seed 1; the powered run draws with seed 0), and the rule stated before it ran:
# the setting with the largest pooled post-event mean CTE gap, zlik-blind − oracle,
# wins. ZLIK never drives here, so nothing is chosen on its numbers.
#   scripts/pilot_latent.sh RUNS OUT   (RUNS: a study's runs, e.g. runs/quick)
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:?usage: scripts/pilot_latent.sh RUNS OUT}
out=${2:?usage: scripts/pilot_latent.sh RUNS OUT}
zlik=${ZLIK_BIN:-target/release/zlik}
mkdir -p "$out"
for speed in 7.0 8.5; do
  for severity in 0.0 0.7; do
    for lead in 3.0 8.0; do
      name="v${speed}-s${severity}-lead${lead}"
      cfg="$out/$name.toml"
      cat > "$cfg" <<TOML
base = "drive-latent"
[drive]
seed = 1
draws = 2
speed = $speed
severity_min = $severity
planners = ["zlik-blind", "oracle"]
[drive.onset]
lead_m = $lead
TOML
      if [ ! -f "$out/$name/drive.json" ]; then
        start=$(date +%s)
        "$zlik" drive --runs "$runs" --config "$cfg" --out "$out/$name" > "$out/$name.log" 2>&1
        echo "$name: $(( $(date +%s) - start )) s" >&2
      fi
    done
  done
done
python3 - "$out" <<'PY'
import json, pathlib, sys
rows = []
for p in sorted(pathlib.Path(sys.argv[1]).glob("*/drive.json")):
    h = {r["class"]: r for r in json.loads(p.read_text())["headroom"]["paused"]}
    a = h["all damaged"]; g = a["headroom"]
    fail = lambda m: a["failed"].get(m, float("nan"))
    rows.append((g["effect"], p.parent.name, g, fail("zlik-blind") - fail("oracle (simulator)")))
print("| setting | blind − oracle, post-event mean CTE (mm) [95 % CI] | failures blind − oracle (points) | clusters |")
print("|---|---|---|---|")
for e, name, g, f in sorted(rows, key=lambda r: r[1]):
    print(f"| {name} | {1e3*e:+.1f} [{1e3*g['ci_low']:+.1f}, {1e3*g['ci_high']:+.1f}] | {100*f:+.0f} | {g['clusters']} |")
best = max(rows)
print(f"\nrule: the largest pooled gap -> {best[1]} ({1e3*best[0]:+.1f} mm)")
PY

#!/usr/bin/env bash
# The main job (README): the whole study from one command — generate the data, embed the
# damage descriptions with MiniLM (fetched offline-ready from PyPI), pre-train, embed
# z_x, train every model, fine-tune AnyCar, evaluate RQ1–RQ4 into runs/<preset>/report.md.
# Re-running resumes: finished stages are skipped. ZLIK_PRESET=paper for a GPU server
# (with ZLIK_DEVICE=gpu); extra arguments go to `zlik reproduce`.
set -euo pipefail
cd "$(dirname "$0")/.."
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
scripts/install_deps.sh
cargo build --locked --release
./target/release/zlik doctor
minilm="$(scripts/fetch_minilm.sh | tail -1)"
./target/release/zlik reproduce --preset "${ZLIK_PRESET:-quick}" --encoder "$minilm" "$@"

#!/usr/bin/env bash
# On a machine with a real GPU: release build, kernel tests on the GPU, benchmark JSON.
# Meant to finish in under 5 minutes.
set -euo pipefail
cd "$(dirname "$0")/.."
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
cargo build --release --locked
./target/release/zlik doctor
cargo test --release --locked --test kernels
ZLIK_DEVICE=gpu ./target/release/zlik bench kernels --json

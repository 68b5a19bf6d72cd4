#!/usr/bin/env bash
# A long run of the mutation fuzzer (fuzz/main.rs says what it covers):
#   scripts/fuzz.sh [SECONDS]   (default 600; a fresh seed, printed, unless ZLIK_FUZZ_SEED)
# The test command runs the same harness for 30 s with seed 0. A failing input is saved
# under target/fuzz-failures/; an abort (e.g. past the 1 GiB cap) leaves the case that
# caused it in target/fuzz-failures/current-<target>.
set -euo pipefail
cd "$(dirname "$0")/.."
export ZLIK_FUZZ_SECONDS="${1:-600}"
export ZLIK_FUZZ_SEED="${ZLIK_FUZZ_SEED:-random}"
if ! cargo test --locked --release --test fuzz; then
    echo "fuzz: failures above; inputs in target/fuzz-failures/ (replay: ZLIK_FUZZ_ONLY=<target> ZLIK_FUZZ_REPLAY=<file> cargo test --release --test fuzz)" >&2
    exit 1
fi

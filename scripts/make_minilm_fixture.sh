#!/usr/bin/env bash
# Makes the MiniLM parity fixture once (committed): reference vectors from Python
# sentence-transformers for kernels_tests/fixtures/minilm_sentences.json. Needs a Python
# with sentence-transformers and torch (PYTHON=...; e.g. a venv with `pip install
# sentence-transformers`). Not part of CI: the fixture is committed.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
model="$(bash "$root/scripts/fetch_minilm.sh" | tail -1)"
HF_HUB_OFFLINE=1 "${PYTHON:-python3}" "$root/scripts/embed_with_sentence_transformers.py" \
    --model "$model" --encoder-name all-MiniLM-L6-v2 \
    --sentences "$root/kernels_tests/fixtures/minilm_sentences.json" \
    --out "$root/kernels_tests/fixtures/minilm_reference.safetensors"

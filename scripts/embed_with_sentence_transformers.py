#!/usr/bin/env python3
"""Embed sentences with Python sentence-transformers into a zlik embedding table (docs/text.md).

Use it for any model you have (e.g. EmbeddingGemma), then `zlik embed --import OUT`.
We also use it once to make the MiniLM parity fixture (scripts/make_minilm_fixture.sh).

    python3 scripts/embed_with_sentence_transformers.py --model DIR_OR_NAME \
        --sentences sentences.json|.txt --out table.safetensors

Table layout: tensor `embeddings` [N, dim] f32, L2-normalised; metadata `sentences`
(JSON array, row order), `encoder` (model identity), `dim`, `source`.
"""
import argparse
import json
import os

import numpy as np
from safetensors.numpy import save_file
from sentence_transformers import SentenceTransformer


def read_sentences(path):
    if path.endswith(".json"):
        with open(path, encoding="utf-8") as f:
            xs = json.load(f)
        if not isinstance(xs, list) or not all(isinstance(x, str) for x in xs):
            raise SystemExit(f"{path}: expected a JSON array of strings")
        return xs
    with open(path, encoding="utf-8") as f:
        return [line.rstrip("\n") for line in f if line.strip()]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--sentences", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--encoder-name", help="identity stored in the table (default: folder name)")
    a = ap.parse_args()
    sentences = read_sentences(a.sentences)
    model = SentenceTransformer(a.model, device="cpu")
    v = model.encode(sentences, batch_size=16, normalize_embeddings=True, convert_to_numpy=True)
    v = np.ascontiguousarray(v, dtype=np.float32)
    name = a.encoder_name or os.path.basename(os.path.normpath(a.model))
    meta = {
        "sentences": json.dumps(sentences, ensure_ascii=False),
        "encoder": name,
        "dim": str(v.shape[1]),
        "source": "sentence-transformers " + __import__("sentence_transformers").__version__,
    }
    save_file({"embeddings": v}, a.out, metadata=meta)
    print(f"{a.out}: {v.shape[0]} sentences x {v.shape[1]}")


if __name__ == "__main__":
    main()

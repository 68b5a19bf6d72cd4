#!/usr/bin/env bash
# Builds the abi3 wheel with maturin, installs it in a venv (.venv-py), trains a tiny
# model, and runs the pytest suite (python/tests) against it and the CLI.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=.venv-py
if [ ! -x "$venv/bin/python" ]; then python3 -m venv "$venv"; fi
# mcap and jsonschema: the official MCAP reader and a JSON Schema validator check our shards.
# ray: the cluster study's tests (python/zlik/study.py); only here, never a dependency of the package.
"$venv/bin/pip" install -q --disable-pip-version-check "maturin>=1.16,<2" numpy pytest "mcap==1.6.0" "jsonschema==4.26.0" \
  "ray==2.53.0"
# ZLIK_PROFILE=release for a release wheel; the test command uses the debug profile,
# whose dependencies `cargo test` has already built.
profile="${ZLIK_PROFILE:-debug}"
flag=(); [ "$profile" = release ] && flag=(--release)
rm -rf target/wheels
"$venv/bin/maturin" build "${flag[@]}" --locked -m python/Cargo.toml -o target/wheels 2>&1 | tail -2
"$venv/bin/pip" install -q --force-reinstall --no-deps target/wheels/zlik-*.whl
cargo build --locked "${flag[@]}" --bin zlik
work="${TMPDIR:-/tmp}/zlik-pytest"
rm -rf "$work"
minilm="${ZLIK_MINILM:-$(scripts/fetch_minilm.sh | tail -1)}"
z=./target/$profile/zlik
# Two seeds and 6 steps: test_study.py runs the same study on Ray and kills a worker
# after a step-4 checkpoint.
study_args="--preset tiny --seeds 2 --max-steps 6 --eval-stride 20"
# shellcheck disable=SC2086
$z reproduce $study_args --datasets "$work/datasets" --runs "$work/runs" --encoder "$minilm" >/dev/null 2>&1 \
  || $z reproduce $study_args --datasets "$work/datasets" --runs "$work/runs" --encoder "$minilm"
export ZLIK_TEST_RUN="$work/runs/tiny/zlik" ZLIK_TEST_DATA="$work/datasets/tiny/test_fwd_test" ZLIK_BIN="$z" ZLIK_MINILM="$minilm"
export ZLIK_TEST_STUDY="$work/runs/tiny" ZLIK_TEST_STUDY_ARGS="$study_args"
"$venv/bin/python" -m pytest -q python/tests "$@"

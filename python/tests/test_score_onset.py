"""`zlik score` on an onset set, through the CLI: runs compared by time since onset on the
validation copies of the damaged training set (docs/experiments.md, "Training for the
onset"). Needs ZLIK_TEST_RUN, ZLIK_TEST_DATA and ZLIK_BIN (scripts/python_test.sh: the
tiny study, whose dataset holds train_4wd_onset)."""
import json
import os
import shutil
import subprocess
from pathlib import Path

RUN = Path(os.environ["ZLIK_TEST_RUN"])
DATASET = Path(os.environ["ZLIK_TEST_DATA"]).parent
BIN = os.environ["ZLIK_BIN"]


def score(tmp_path, *args):
    out = tmp_path / "onset.json"
    p = subprocess.run([BIN, "score", *args, "--device", "cpu", "--out", str(out)], capture_output=True, text=True)
    return p, (json.loads(out.read_text()) if p.returncode == 0 else None)


def test_two_runs_are_compared_per_bucket_on_the_validation_copies(tmp_path):
    twin = tmp_path / "twin"
    shutil.copytree(RUN, twin)
    p, s = score(tmp_path, "--run", str(RUN), "--run", str(twin), "--data", str(DATASET / "train_4wd_onset"),
                 "--validation")
    assert p.returncode == 0, p.stderr
    assert s["runs"] == [RUN.name, "twin"] and s["validation_only"]
    # The tiny config holds out a fifth of the 10 damaged-set trials.
    assert s["trials"] == 2
    for bucket, classes in s["buckets"].items():
        row = classes["overall"]
        # The same weights score the same; before t0 "no damage" is what the monitor says.
        assert row[RUN.name]["mse"] == row["twin"]["mse"], bucket
        if bucket == "before":
            assert row[RUN.name]["mse"] == row[f"{RUN.name} (no damage)"]["mse"]
    assert {"before", "announced", "straddling", "settled"} <= set(s["buckets"])
    families = {c["family"] for c in s["comparisons"]}
    assert families == {"Onset validation", "Onset"}
    twins = [c for c in s["comparisons"] if c["family"] == "Onset validation"]
    assert all(c["effect"] == 0 and c["b"] == "twin" for c in twins)


def test_comparing_runs_off_an_onset_set_is_refused_by_name(tmp_path):
    p, _ = score(tmp_path, "--run", str(RUN), "--run", str(RUN), "--data", os.environ["ZLIK_TEST_DATA"])
    assert p.returncode != 0 and "holds no onset set" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr and "panicked" not in p.stderr

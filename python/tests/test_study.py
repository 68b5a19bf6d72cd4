"""The Ray study (`python -m zlik.study`) against `zlik reproduce`: the same results bit
for bit although a worker is killed mid-training, one trainer per run folder, and a stage
that fails for good stops the graph naming itself. Needs ZLIK_TEST_STUDY (a study folder
`zlik reproduce $ZLIK_TEST_STUDY_ARGS` made) and ZLIK_BIN; scripts/python_test.sh
provides both and installs Ray."""
import json
import os
import shlex
import signal
import struct
import subprocess
import sys
import time

import pytest

try:
    import ray
except ImportError:  # Ray is in the test venv only (scripts/python_test.sh)
    if os.environ.get("CI") == "true":
        raise
    pytest.skip("ray is not installed (scripts/python_test.sh installs it)", allow_module_level=True)

BIN = os.environ["ZLIK_BIN"]
REFERENCE = os.environ["ZLIK_TEST_STUDY"]
ARGS = shlex.split(os.environ["ZLIK_TEST_STUDY_ARGS"])
MINILM = os.environ["ZLIK_MINILM"]
# Killed mid-training: seed 1's ZLIK, after its step-4 checkpoint (of 6).
HELD = "seed1/zlik"


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


def driver(address, root, encoder=MINILM, env=None):
    cmd = [sys.executable, "-m", "zlik.study", "--address", address, "--zlik", BIN, *ARGS]
    cmd += ["--datasets", f"{root}/datasets", "--runs", f"{root}/runs", "--encoder", str(encoder)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def tensors(path):
    """A safetensors file's tensors as {name: (dtype, shape, bytes)}; the metadata
    (paths, timings) left out."""
    with open(path, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        header = json.loads(f.read(n))
        data = f.read()
    header.pop("__metadata__", None)
    return {k: (v["dtype"], v["shape"], data[v["data_offsets"][0] : v["data_offsets"][1]]) for k, v in header.items()}


def wait_for(path, proc, seconds=300):
    t = time.time()
    while not os.path.exists(path):
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the study ended before {path} appeared:\n{out}\n{err}")
        assert time.time() - t < seconds, f"no {path} after {seconds} s"
        time.sleep(0.1)
    time.sleep(0.1)  # the marker's content is written right after it is created
    return open(path).read().split()


def test_ray_study_equals_reproduce_with_a_worker_killed_mid_training(cluster, tmp_path):
    env = dict(os.environ, ZLIK_TEST_HOLD=f"{HELD}@4")
    proc = driver(cluster, tmp_path, env=env)
    held_dir = tmp_path / "runs/tiny" / HELD
    pid, worker = map(int, wait_for(held_dir / "held.pid", proc))
    # While it holds the folder, a second trainer of that folder is refused.
    graph = json.loads(
        subprocess.check_output(
            [BIN, "reproduce", *ARGS, "--datasets", f"{tmp_path}/datasets", "--runs", f"{tmp_path}/runs"]
            + ["--encoder", MINILM, "--stages", "--json"]
        )
    )
    node = next(n for n in graph["stages"] if n["id"] == HELD)
    second = subprocess.run([BIN, *node["argv"]], capture_output=True, text=True)
    assert second.returncode != 0 and "in use by another trainer" in second.stderr, second.stderr
    # The held trainer's parent is the Ray worker running the task: kill it, as a node
    # loss or the OOM killer would.
    cmdline = open(f"/proc/{worker}/cmdline", "rb").read().replace(b"\0", b" ").decode()
    assert "ray" in cmdline, f"pid {worker} is not a Ray worker: {cmdline}"
    os.kill(worker, signal.SIGKILL)
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, f"{out}\n{err}"
    # The retried task resumed from the step-4 checkpoint, and the trainer it replaced is gone.
    log = open(tmp_path / "runs/tiny/logs" / (HELD.replace("/", "-") + ".log")).read()
    assert "at step 4" in log and "resumed" in log, log
    assert not os.path.exists(f"/proc/{pid}") or "zombie" in open(f"/proc/{pid}/status").read().lower()
    # One line per stage, the report's place last.
    finished = [line.split(":")[0][3:] for line in out.splitlines() if line.startswith("== ")]
    assert sorted(finished) == sorted(n["id"] for n in graph["stages"]), out
    # A stage running alone (the first, the last) gets the node's 2 CPUs; seeds side by side 1 each.
    threads = {line.split(":")[0][3:]: line.rsplit(", ", 1)[1] for line in out.splitlines() if line.startswith("== ")}
    assert threads["generate"] == threads["eval"] == "2 threads)", out
    assert threads["seed0/zlik"] == threads["seed1/zlik"] == "1 threads)", out
    assert f"report: {tmp_path}/runs/tiny/report.md" in out
    # Bit for bit: results.json, and every trained tensor (1 thread per task here, the
    # reference trained with 2: results do not depend on a worker's core count).
    ours, ref = tmp_path / "runs/tiny", REFERENCE
    assert open(ours / "results.json", "rb").read() == open(f"{ref}/results.json", "rb").read()
    for run in ["pretrain", "zlik", "anycar-ft-20s", "seed1/pretrain", HELD, "seed1/anycar-ft-10m"]:
        a, b = tensors(ours / run / "best.safetensors"), tensors(f"{ref}/{run}/best.safetensors")
        assert a.keys() == b.keys() and all(a[k] == b[k] for k in a), run


def test_a_stage_that_fails_for_good_stops_the_graph(cluster, tmp_path):
    proc = driver(cluster, tmp_path, encoder=tmp_path / "no-such-encoder")
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 1, f"{out}\n{err}"
    assert "stage embed failed" in err and "--stage embed" in err, err
    assert "no-such-encoder" in err.split("--- last lines ---")[1], err
    assert not (tmp_path / "runs/tiny/pretrain").exists(), "a stage after the failed one ran"

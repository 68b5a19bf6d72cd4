"""The Python package against the CLI on the same inputs, shape/dtype errors, batch vs
loop equivalence. Needs ZLIK_TEST_RUN (a trained run folder), ZLIK_TEST_DATA (a set of
shards) and ZLIK_BIN (the zlik binary); scripts/python_test.sh provides them."""
import json
import os
import subprocess
import sys
import threading

import numpy as np
import pytest

import zlik

RUN = os.environ["ZLIK_TEST_RUN"]
DATA = os.environ["ZLIK_TEST_DATA"]
BIN = os.environ["ZLIK_BIN"]


@pytest.fixture(scope="module")
def model():
    return zlik.Model.load(RUN, device="cpu")


@pytest.fixture(scope="module")
def batch():
    return next(zlik.Dataset(DATA).windows(H=40, P=10, split="all", batch_size=6, stride=37))


def test_dataset_windows_are_raw_and_labelled(batch):
    assert batch["history"].shape == (6, 40, 8) and batch["history"].dtype == np.float32
    assert batch["future_cmds"].shape == (6, 10, 2) and batch["targets"].shape == (6, 10, 6)
    assert len(batch["classes"]) == 6 and all(isinstance(c, str) for c in batch["classes"])
    # Future commands are the last two channels of the rows after the history (docs/data.md, "Conventions").
    assert np.all(np.abs(batch["future_cmds"][:, :, 0]) < 20)


def test_predict_matches_the_cli(model, batch, tmp_path):
    desc = list(batch["descriptions"])
    ours = model.predict(batch["history"], batch["future_cmds"], desc)
    inp = {"history": batch["history"].tolist(), "future_cmds": batch["future_cmds"].tolist(), "description": desc,
           "pose": [[1.0, 2.0, 0.0, 0.0, 0.0, 0.5]] * 6}
    (tmp_path / "in.json").write_text(json.dumps(inp))
    subprocess.run([BIN, "predict", "--run", RUN, "--input", str(tmp_path / "in.json"), "--out", str(tmp_path / "out.json")],
                   check=True, capture_output=True)
    cli = json.loads((tmp_path / "out.json").read_text())
    np.testing.assert_allclose(ours, np.array(cli["deltas"], np.float32), rtol=1e-5, atol=1e-6)
    poses = model.rollout(np.array([1.0, 2.0, 0.0, 0.0, 0.0, 0.5]), batch["history"], batch["future_cmds"], desc)
    np.testing.assert_allclose(poses, np.array(cli["poses"]), rtol=1e-6, atol=1e-6)


def test_batch_equals_loop(model, batch):
    desc = list(batch["descriptions"])
    whole = model.predict(batch["history"], batch["future_cmds"], desc)
    for i in range(6):
        one = model.predict(batch["history"][i], batch["future_cmds"][i], desc[i])
        np.testing.assert_allclose(one[0], whole[i], rtol=1e-5, atol=1e-6)


def test_embedding_input_equals_text_input(model, batch):
    d = batch["descriptions"][0]
    z = model.embed(d)
    assert z.shape == (model.damage_dim,)
    a = model.predict(batch["history"][0], batch["future_cmds"][0], d)
    b = model.predict(batch["history"][0], batch["future_cmds"][0], z)
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


def test_an_unseen_sentence_is_embedded_on_the_spot(model, batch):
    z = model.embed("A meteorite bent the left front strut and the right rear tyre is slightly flat.")
    assert z.shape == (model.damage_dim,) and np.all(np.isfinite(z))


def test_shape_and_dtype_errors(model, batch):
    h, u, d = batch["history"], batch["future_cmds"], batch["descriptions"][0]
    with pytest.raises(ValueError, match=r"history: expected shape \[40, 8\]"):
        model.predict(h[:, :30], u, d)
    with pytest.raises(ValueError, match="future_cmds"):
        model.predict(h, u[:, :, :1], d)
    with pytest.raises(ValueError, match="real-valued"):
        model.predict(h.astype(str), u, d)
    with pytest.raises(ValueError, match="batch 6 but future_cmds 1"):
        model.predict(h, u[:1], d)
    with pytest.raises(ValueError, match="6 strings"):
        model.predict(h, u, ["one", "two"])
    with pytest.raises(ValueError, match="needs a damage description"):
        model.predict(h, u)
    with pytest.raises(ValueError, match="non-finite"):
        bad = h.copy()
        bad[0, 0, 0] = np.nan
        model.predict(bad, u, d)
    with pytest.raises(FileNotFoundError):
        zlik.Model.load("/nonexistent/run")
    with pytest.raises(ValueError, match="split"):
        next(zlik.Dataset(DATA).windows(split="nope"))


def test_errors_for_bad_files_are_zlik_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="best.safetensors"):
        zlik.Model.load(tmp_path)  # a folder, but no trained run in it
    (tmp_path / "best.safetensors").write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{broken")
    with pytest.raises(zlik.ZlikError, match="corrupt"):
        zlik.Model.load(tmp_path)


def test_compute_releases_the_gil(model, batch):
    # Another Python thread keeps running while predictions are computed.
    ticks, stop = [], threading.Event()

    def tick():
        while not stop.is_set():
            ticks.append(1)

    t = threading.Thread(target=tick)
    t.start()
    h = np.repeat(batch["history"], 64, axis=0)
    u = np.repeat(batch["future_cmds"], 64, axis=0)
    model.predict(h, u, batch["descriptions"][0])
    stop.set()
    t.join()
    assert len(ticks) > 100


def test_class_signature_script_reports_an_auc_per_damaged_class():
    script = os.path.join(os.path.dirname(__file__), "..", "..", "scripts", "class_signature.py")
    out = subprocess.run([sys.executable, script, DATA, "40"], capture_output=True, text=True, check=True).stdout
    rows = [line.split() for line in out.splitlines()[2:]]
    assert {r[0] for r in rows} >= {"broken_axle", "fall"}, out
    for r in rows:
        assert all(0.0 <= float(v) <= 1.0 for v in r[2:]), out


def _safetensors(path):
    """A safetensors file read with the format's own rules (8-byte header length, JSON header)."""
    raw = open(path, "rb").read()
    n = int.from_bytes(raw[:8], "little")
    header = json.loads(raw[8:8 + n])
    meta = header.pop("__metadata__", {})
    body = raw[8 + n:]
    dtypes = {"F32": "<f4", "I64": "<i8"}
    tensors = {k: np.frombuffer(body[v["data_offsets"][0]:v["data_offsets"][1]], dtype=dtypes[v["dtype"]])
               .reshape(v["shape"]) for k, v in header.items()}
    return tensors, meta


def test_state_dict_is_the_checkpoint_under_model(model):
    sd = model.state_dict()
    tensors, meta = _safetensors(os.path.join(RUN, "best.safetensors"))
    assert meta["zlik.checkpoint_format"] == "3"
    assert sorted(sd) == sorted(k[len("model."):] for k in tensors if k.startswith("model."))
    # The one int64 kind: BatchNorm counts of the carried text head, 0-d as PyTorch has them.
    ints = {k: v for k, v in tensors.items() if v.dtype == np.int64}
    assert ints and all(k.startswith("text_head.") and k.endswith(".num_batches_tracked") for k in ints), ints
    assert all(v.shape == () and v > 0 for v in ints.values()), ints
    assert "seg_embed.weight" in sd and sd["seg_embed.weight"].dtype == np.float32
    for k, v in sd.items():
        np.testing.assert_array_equal(v, tensors["model." + k])


def test_planner_rollouts_equal_predict_then_rollout(model, batch):
    """K sequences from one history: one window equals predict + rollout; longer
    horizons chain windows; unbatched in, unbatched out; writable float64 out, the
    dtype of rollout's and Sim's world poses."""
    h, desc = batch["history"][0], batch["descriptions"][0]
    pose = np.array([1.0, 2.0, 0.0, 0.0, 0.0, 0.5])
    cmds = np.stack([batch["future_cmds"][i] for i in range(4)])
    poses = model.rollouts(h, cmds, desc, pose)
    assert poses.shape == (4, model.horizon, 6) and poses.dtype == np.float64 and poses.flags.writeable
    want = model.rollout(pose, np.repeat(h[None], 4, axis=0), cmds, desc)
    assert want.dtype == poses.dtype == zlik.Sim().pose.dtype
    np.testing.assert_allclose(poses, want, rtol=1e-5, atol=1e-4)
    long = model.rollouts(h, np.concatenate([cmds[0]] * 3)[:25], desc, pose)
    assert long.shape == (25, 6) and np.all(np.isfinite(long))
    np.testing.assert_allclose(long[:model.horizon], poses[0], rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="cmds"):
        model.rollouts(h, cmds[..., :1], desc)
    # [B, H, 8] histories broadcast against the same K samples: [B, K, T, 6].
    hs = np.stack([h, batch["history"][1]])
    ps = np.stack([pose, np.array([-3.0, 0.5, 0.0, 0.0, 0.0, -1.0])])
    both = model.rollouts(hs, cmds, desc, ps)
    assert both.shape == (2, 4, model.horizon, 6)
    np.testing.assert_allclose(both[0], poses, rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(both[1], model.rollouts(hs[1], cmds, desc, ps[1]), rtol=1e-6, atol=1e-5)
    with pytest.raises(ValueError, match="pose"):
        model.rollouts(hs, cmds, desc, pose)


def test_history_from_poses_gives_the_body_frame_deltas():
    # 0.4 m forward and 0.05 rad left per step, from a pose facing +y.
    poses, yaw = [[0.0, 0.0, 0.0, 0.0, 0.0, np.pi / 2]], np.pi / 2
    for _ in range(5):
        x, y = poses[-1][0] + 0.4 * np.cos(yaw), poses[-1][1] + 0.4 * np.sin(yaw)
        yaw += 0.05
        poses.append([x, y, 0.0, 0.0, 0.0, yaw])
    rows = zlik.history_from_poses(poses, [[8.0, 1.0]] * 5)
    assert rows.shape == (5, 8) and rows.dtype == np.float32
    np.testing.assert_allclose(rows[:, 0], 0.4, atol=1e-6)
    np.testing.assert_allclose(rows[:, 1], 0.0, atol=1e-6)
    np.testing.assert_allclose(rows[:, 5], 0.05, atol=1e-6)
    np.testing.assert_allclose(rows[:, 6:], [[8.0, 1.0]] * 5)
    with pytest.raises(ValueError, match=r"\[H\+1, 6\]"):
        zlik.history_from_poses(poses[:3], [[8.0, 1.0]] * 5)


def test_a_tiny_closed_loop_drive(tmp_path):
    """`zlik drive` on the tiny study: every model of the matrix, the same draws."""
    runs = os.path.dirname(RUN)
    subprocess.run([BIN, "drive", "--runs", runs, "--config", "drive-tiny", "--out", str(tmp_path), "--device", "cpu"],
                   check=True, capture_output=True)
    eps = json.loads((tmp_path / "drive.json").read_text())["episodes"]
    models = {e["model"] for e in eps}
    assert models == {"zlik (true description)", 'zlik ("no damage")', "clean", "anycar (zero-shot)",
                      "oracle (simulator)"}, models
    assert len(eps) == 10 and all(e["time_s"] > 2.0 for e in eps)
    told = {(e["model"], e["class"]): e["description"] for e in eps}
    assert told[("zlik (true description)", "broken_axle")] != told[('zlik ("no damage")', "broken_axle")]
    assert (tmp_path / "drive_broken_axle.png").exists() and "## broken_axle" in (tmp_path / "drive.md").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(open(os.path.join(os.path.dirname(__file__), "..", "..", "configs", "drive-tiny.toml")).read()
                   .replace('courses = ["straight"]', 'courses = ["moon"]'))
    r = subprocess.run([BIN, "drive", "--runs", runs, "--config", str(bad), "--out", str(tmp_path / "x")],
                       capture_output=True, text=True)
    assert r.returncode != 0 and "moon" in r.stderr and "figure-eight" in r.stderr, r.stderr


def test_the_numpy_mppi_example_closes_the_loop():
    """examples/mppi.py over the tiny model and the simulator: it drives, stays finite,
    and the simulator is seeded (the same damage and description for the same seed)."""
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "examples"))
    import mppi

    model = zlik.Model.load(RUN, device="cpu")
    a, b = zlik.Sim("test_fwd", "broken_axle", 3), zlik.Sim("test_fwd", "broken_axle", 3)
    assert a.description and a.description == b.description
    assert zlik.Sim("test_fwd", "none", 3).description != a.description
    poses, errors = mppi.drive(model, a, a.description, seconds=3.0, samples=16)
    assert poses.shape[1] == 6 and np.all(np.isfinite(poses)) and len(errors) > 10
    assert poses[-1, 0] > 5.0, "the car moved forward"
    with pytest.raises(ValueError, match="damage"):
        zlik.Sim("test_fwd", "a melted engine")


def test_an_imported_ros2_bag_feeds_the_model(tmp_path, model, batch):
    """A rosbags-written bag (kernels_tests/fixtures/ros2) through `zlik data import-ros2`:
    its trials window and predict like generated ones, with finite errors."""
    bag = os.path.join(os.path.dirname(__file__), "..", "..", "kernels_tests", "fixtures", "ros2", "straight")
    out = tmp_path / "robot"
    told = batch["descriptions"][0]  # a sentence the tiny model's table holds
    subprocess.run([BIN, "data", "import-ros2", bag, "--out", str(out), "--vehicle", "scale_10th",
                    "--description", told, "--damage-class", "tire_puncture"], check=True, capture_output=True)
    got = next(zlik.Dataset(str(out)).windows(H=model.history, P=model.horizon, stride=5, batch_size=10**6))
    assert len(got["history"]) > 0 and set(got["classes"]) == {"tire_puncture"}
    assert set(got["descriptions"]) == {told}
    pred = model.predict(got["history"], got["future_cmds"], got["descriptions"])
    assert pred.shape == got["targets"].shape and np.all(np.isfinite(pred))
    # `zlik score` on the same windows: its raw delta RMSE is numpy's on these predictions.
    subprocess.run([BIN, "score", "--run", RUN, "--data", str(out), "--stride", "5", "--device", "cpu",
                    "--out", str(tmp_path / "score.json")], check=True, capture_output=True)
    s = json.loads((tmp_path / "score.json").read_text())
    assert s["overall"]["windows"] == len(pred) and list(s["by_class"]) == ["tire_puncture"]
    rmse = np.sqrt(np.mean((pred.astype(np.float64) - got["targets"]) ** 2, axis=(0, 1)))
    np.testing.assert_allclose(s["delta_rmse"], rmse, rtol=1e-4, atol=1e-7)


def test_the_device_is_shown_and_auto_honours_zlik_device(monkeypatch):
    """`device="auto"` reads ZLIK_DEVICE as the CLI's --device does; the model says
    where it runs; a bad value names where it came from."""
    assert "cpu" in zlik.Model.load(RUN, device="cpu").device.lower()
    monkeypatch.setenv("ZLIK_DEVICE", "cpu")
    assert "cpu" in zlik.Model.load(RUN).device.lower()
    monkeypatch.setenv("ZLIK_DEVICE", "tpu")
    with pytest.raises(ValueError, match="ZLIK_DEVICE"):
        zlik.Model.load(RUN)


def test_windows_stream_in_batches_of_any_size():
    """Batches are assembled one at a time (the iterator holds window picks, not arrays)
    and concatenate to the same windows whatever the batch size, the last one short."""
    ds = zlik.Dataset(DATA)
    n = len(ds._d.batches(40, 10, "val", 5, 0, 1))
    small = list(ds.windows(H=40, P=10, split="val", batch_size=7, stride=5))
    (whole,) = ds.windows(H=40, P=10, split="val", batch_size=n, stride=5)
    assert len(small) == -(-n // 7) and 0 < len(small[-1]["trial_ids"]) <= 7
    for key in ("history", "future_cmds", "targets"):
        np.testing.assert_array_equal(np.concatenate([b[key] for b in small]), whole[key])
    for key in ("classes", "descriptions", "trial_ids"):
        assert sum((b[key] for b in small), []) == whole[key]
    with pytest.raises(ValueError, match="split"):
        next(ds.windows(split="dev"))


def test_the_torch_modules_import_as_package_modules_and_as_scripts(tmp_path):
    """zlik.torch_bench and zlik.torch_ref import from the installed package, and
    torch_ref.py still runs as a script next to torch_bench.py. torch is not installed
    here (CI never installs it), so a stand-in package gives the names they use at import."""
    stub = tmp_path / "torch"
    (stub / "nn").mkdir(parents=True)
    (stub / "__init__.py").write_text("from . import nn\n")
    (stub / "nn" / "__init__.py").write_text("class Module:\n    pass\nfrom . import functional\n")
    (stub / "nn" / "functional.py").write_text("")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    code = "import zlik.torch_bench, zlik.torch_ref; print(zlik.torch_bench.FIGURES[0])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "quick-train", out.stderr
    # As `python torch_ref.py bench` imports it: a top-level module beside torch_ref.py.
    here = os.path.dirname(zlik.__file__)
    code = f"import sys; sys.path.insert(0, {here!r}); import torch_bench; print(torch_bench.Zlik.__name__)"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "Zlik", out.stderr

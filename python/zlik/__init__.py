"""ZLIK damage-conditioned kinodynamics from Python.

    import numpy as np, zlik
    model = zlik.Model.load("runs/quick/zlik")                  # a run folder or checkpoint
    hist = np.zeros((40, 8), np.float32)                         # raw deltas + commands
    cmds = np.tile([[2.0, 0.1]], (10, 1)).astype(np.float32)     # next P commands
    d = model.predict(hist, cmds, "the rear left half-shaft is snapped")   # [1, 10, 6]
    poses = model.rollout(np.zeros(6), hist, cmds, "the rear left half-shaft is snapped")

Arrays are raw (un-normalised); the model applies the statistics stored with it. Shape
and dtype problems raise ValueError, missing files FileNotFoundError, the rest
zlik.ZlikError, with the same messages as the CLI. Compute releases the GIL.
"""
from __future__ import annotations

from typing import Iterator, List, Optional, Sequence, Union

import numpy as np

from . import _zlik
from ._zlik import ZlikError

__all__ = ["Model", "Dataset", "Sim", "ZlikError", "history_from_poses"]

Description = Union[str, Sequence[str], np.ndarray, None]


def _floats(x, name: str, inner: int, length: int) -> np.ndarray:
    """`[length, inner]` or `[B, length, inner]` real array → contiguous float32 `[B, length, inner]`."""
    a = np.asarray(x)
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{name}: expected a real-valued array, got dtype {a.dtype}")
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[1:] != (length, inner):
        raise ValueError(f"{name}: expected shape [{length}, {inner}] or [B, {length}, {inner}], got {list(np.shape(x))}")
    return np.ascontiguousarray(a, dtype="<f4")


class Model:
    """A trained kinodynamics model (ZLIK or a baseline), loaded from its checkpoint."""

    def __init__(self, inner: "_zlik.Model"):
        self._m = inner

    @staticmethod
    def load(path, device: str = "auto", minilm: Optional[str] = None) -> "Model":
        """Load a run folder (its best.safetensors) or a checkpoint file.

        device: "auto" ($ZLIK_DEVICE when set, as the CLI's --device), "cpu", "gpu" or
        "lavapipe". minilm: the sentence-encoder folder
        for descriptions the model's z_x table lacks (default: the one recorded at
        training time, or $ZLIK_MINILM).
        """
        return Model(_zlik.Model.load(str(path), device, None if minilm is None else str(minilm)))

    kind = property(lambda self: self._m.kind, doc="zlik, clean, monolithic, monolithic-large or anycar")
    history = property(lambda self: self._m.history, doc="H, history steps")
    horizon = property(lambda self: self._m.horizon, doc="P, predicted steps")
    damage_dim = property(lambda self: self._m.damage_dim, doc="width of z_x")
    uses_damage = property(lambda self: self._m.uses_damage, doc="whether the model reads a description")
    device = property(lambda self: self._m.device, doc="the backend the model runs on, by name")

    def state_dict(self) -> "dict[str, np.ndarray]":
        """The model's weights by their PyTorch `state_dict` names (a ZLIK's are those of
        `zlik.torch_ref.Zlik`), float32 arrays."""
        return {name: np.frombuffer(raw, dtype="<f4").reshape(shape).copy()
                for name, shape, raw in self._m.state_dict()}

    def embed(self, text: Union[str, Sequence[str]]) -> np.ndarray:
        """z_x of one text `[damage_dim]` or of a list `[n, damage_dim]` (float32)."""
        one = isinstance(text, str)
        texts = [text] if one else list(text)
        if not all(isinstance(t, str) for t in texts):
            raise ValueError("embed: expected a string or a list of strings")
        z = np.frombuffer(self._m.embed(texts), dtype="<f4").reshape(len(texts), self.damage_dim)
        return z[0] if one else z

    def _z(self, description: Description, b: int) -> Optional[bytes]:
        if not self.uses_damage:
            return None
        if description is None:
            raise ValueError(f"{self.kind} needs a damage description (a string, B strings or a [B, {self.damage_dim}] embedding)")
        if isinstance(description, str):
            z = np.repeat(self.embed(description)[None], b, axis=0)
        elif isinstance(description, np.ndarray) and description.dtype.kind == "f":
            z = description.reshape(1, -1) if description.ndim == 1 else description
            if z.shape[0] == 1 and b > 1:
                z = np.repeat(z, b, axis=0)
            if z.shape != (b, self.damage_dim):
                raise ValueError(f"description embedding: expected [{self.damage_dim}] or [{b}, {self.damage_dim}], got {list(description.shape)}")
        else:
            texts = list(description)
            if len(texts) != b or not all(isinstance(t, str) for t in texts):
                raise ValueError(f"description: expected one string or {b} strings, got {len(texts)} items")
            z = self.embed(texts)
        return np.ascontiguousarray(z, dtype="<f4").tobytes()

    def predict(self, history, future_cmds, description: Description = None) -> np.ndarray:
        """Raw history `[H, 8]`/`[B, H, 8]` and future commands `[P, 2]`/`[B, P, 2]` →
        predicted raw pose deltas `[B, P, 6]` (float32)."""
        h = _floats(history, "history", 8, self.history)
        u = _floats(future_cmds, "future_cmds", 2, self.horizon)
        if h.shape[0] != u.shape[0]:
            raise ValueError(f"history has batch {h.shape[0]} but future_cmds {u.shape[0]}")
        b = h.shape[0]
        y = self._m.predict(b, h.tobytes(), u.tobytes(), self._z(description, b))
        return np.frombuffer(y, dtype="<f4").reshape(b, self.horizon, 6).copy()

    def rollout(self, pose, history, future_cmds, description: Description = None) -> np.ndarray:
        """World poses `[B, P, 6]` (float64, [x, y, z, roll, pitch, yaw]) reached from the
        current pose `[6]`/`[B, 6]` by the predicted deltas (docs/data.md conventions)."""
        d = self.predict(history, future_cmds, description)
        p = np.asarray(pose, dtype="<f8")
        p = p[None] if p.ndim == 1 else p
        if p.shape == (1, 6):
            p = np.repeat(p, d.shape[0], axis=0)
        if p.shape != (d.shape[0], 6):
            raise ValueError(f"pose: expected [6] or [{d.shape[0]}, 6], got {list(np.shape(pose))}")
        out = _zlik.rollout(np.ascontiguousarray(p).tobytes(), d.tobytes(), self.horizon)
        return np.frombuffer(out, dtype="<f8").reshape(d.shape[0], self.horizon, 6).copy()


    def rollouts(self, history, cmds, description: Description = None, pose=None) -> np.ndarray:
        """A planner's call: K command sequences from one state, to any horizon T.

        history `[H, 8]` (raw, as `history_from_poses` makes it) or `[B, H, 8]` (B
        states, each rolled out with the same K samples), cmds `[K, T, 2]` (or `[T, 2]`:
        one sequence), pose `[6]` or `[B, 6]` the current world pose(s) (default: zeros,
        so poses are relative to now). The description is embedded once. Returns world
        poses `[K, T, 6]`, or `[B, K, T, 6]` for batched histories (float64), with the
        unbatched axes dropped again; a sample whose prediction went non-finite has NaN
        poses from that step on (score it as infinitely costly). The window slides by
        P steps per model call (docs/data.md, "Conventions")."""
        h = np.ascontiguousarray(history, dtype="<f4")
        batched = h.ndim == 3
        if h.shape[-2:] != (self.history, 8) or h.ndim not in (2, 3) or (batched and h.shape[0] == 0):
            raise ValueError(f"history: expected [{self.history}, 8] or [B, {self.history}, 8], got {list(h.shape)}")
        b = h.shape[0] if batched else 1
        u = np.ascontiguousarray(cmds, dtype="<f4")
        single = u.ndim == 2
        if single:
            u = u[None]
        if u.ndim != 3 or u.shape[2] != 2 or u.shape[0] == 0 or u.shape[1] == 0:
            raise ValueError(f"cmds: expected [K, T, 2] or [T, 2], got {list(np.shape(cmds))}")
        k, t = u.shape[0], u.shape[1]
        p = np.zeros((b, 6)) if pose is None else np.asarray(pose, dtype="<f8")
        if p.shape != ((b, 6) if batched else (6,)):
            want = f"[{b}, 6]" if batched else "[6]"
            raise ValueError(f"pose: expected {want} for these histories, got {list(p.shape)}")
        z = self._z(description, 1)
        out, _finite = self._m.rollouts(h.tobytes(), p.reshape(b, 6).tolist(), u.tobytes(), k, t, z)
        # float64 like every world pose of this API (rollout, Sim.pose); the planner keeps
        # f32 poses (millimetres at 10 km), so the values are those floats exactly.
        poses = np.frombuffer(out, dtype="<f4").reshape(b, k, t, 6).astype(np.float64)
        if not batched:
            poses = poses[0]
        return poses[..., 0, :, :] if single else poses


def history_from_poses(poses, cmds) -> np.ndarray:
    """`[H, 8]` history rows (float32) from the last H+1 world poses `[H+1, 6]` and the H
    commands `[H, 2]` driven between them: row k = (delta(pose_k, pose_k+1), cmd_k), the
    body-frame deltas of docs/data.md, "Conventions"."""
    p = np.asarray(poses, dtype="<f8")
    u = np.asarray(cmds, dtype="<f8")
    if p.ndim != 2 or p.shape[1] != 6 or u.ndim != 2 or u.shape[1] != 2 or p.shape[0] != u.shape[0] + 1:
        raise ValueError(f"poses must be [H+1, 6] and cmds [H, 2]; got {list(p.shape)} and {list(u.shape)}")
    out = _zlik.history_from_poses(p.tolist(), u.tolist())
    return np.frombuffer(out, dtype="<f4").reshape(u.shape[0], 8)


class Sim:
    """The simulator, one 50 ms command at a time: `Sim("test_fwd", "broken_axle", seed)`
    draws that class's damage (seeded) and settles the car at the origin facing +x.
    `description` is the sentence a health monitor would give for it."""

    def __init__(self, vehicle: str = "test_fwd", damage: str = "none", seed: int = 0):
        self._s = _zlik.Sim(vehicle, damage, seed)

    @property
    def description(self) -> str:
        return self._s.description

    @property
    def pose(self) -> np.ndarray:
        return np.array(self._s.pose)

    @property
    def rolled_over(self) -> bool:
        return self._s.rolled_over

    def step(self, cmd) -> np.ndarray:
        """Drive `[v, ω]` (m/s, rad/s) for one step; the world pose `[6]` after it."""
        v, w = (float(x) for x in np.asarray(cmd, dtype=float).reshape(2))
        return np.array(self._s.step(v, w))


class Dataset:
    """MCAP shards of one set (or a dataset folder of sets)."""

    def __init__(self, path):
        self._d = _zlik.Dataset(str(path))

    def __len__(self) -> int:
        return len(self._d)

    def windows(self, H: int = 40, P: int = 10, split: str = "all", batch_size: int = 1024,
                stride: int = 1, seed: int = 0) -> Iterator[dict]:
        """Batches of raw windows: dicts with history [B, H, 8], future_cmds [B, P, 2],
        targets [B, P, 6] (float32), classes, descriptions and trial_ids (lists of str).
        split: all, or train / val / test (a seeded 80/10/10 split by trial)."""
        if H <= 0 or P <= 0 or batch_size <= 0 or stride <= 0:
            raise ValueError("H, P, batch_size and stride must be positive")
        # Assembled one batch at a time in Rust: memory stays one batch, not every window.
        it = self._d.batches(H, P, split, stride, seed, batch_size)
        while (got := it.next_batch()) is not None:
            n, h, u, y, cls, desc, tid = got
            yield {"history": np.frombuffer(h, dtype="<f4").reshape(n, H, 8).copy(),
                   "future_cmds": np.frombuffer(u, dtype="<f4").reshape(n, P, 2).copy(),
                   "targets": np.frombuffer(y, dtype="<f4").reshape(n, P, 6).copy(),
                   "classes": cls, "descriptions": desc, "trial_ids": tid}

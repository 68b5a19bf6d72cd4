"""MPPI in numpy over a trained zlik model, closing the loop through the simulator.

The same controller as `src/plan/mppi.rs` (Williams et al. 2017), as a robotics user
would write it around `zlik.Model.rollouts`: sample K noisy command sequences around a
nominal one, roll them all out with the model in one call, weight them by
exp(-cost / lambda), move the nominal to the weighted mean, drive its first command.

    python examples/mppi.py runs/quick/zlik --damage broken_axle --seconds 8

The description the model is told is the simulator's own for the drawn damage (what a
health monitor would say); `--tell "no damage"` shows what ignoring it costs.
"""
import argparse

import numpy as np

import zlik

DT = 0.05  # the model's and the simulator's 20 Hz (docs/data.md, "Conventions")


def lane_change(length=80.0, width=3.5, start=25.0, span=25.0, step=0.5):
    """A reference path: straight, then a smooth 3.5 m lane change, then straight."""
    x = np.arange(0.0, length + step, step)
    s = np.clip((x - start) / span, 0.0, 1.0)
    return np.stack([x, width * (3 * s**2 - 2 * s**3)], axis=1)


def distance_to_path(xy, path):
    """Distance of each point `[..., 2]` to the nearest path vertex (0.5 m apart)."""
    d = np.linalg.norm(xy[..., None, :] - path, axis=-1)
    return d.min(axis=-1)


def costs(poses, cmds, pose, path, speed, prev, w_path=5.0, w_speed=0.5, w_effort=0.1, w_steer_rate=4.0):
    """Per-sample cost of rollouts `[K, T, 6]` from `pose` driven by `cmds` `[K, T, 2]`
    after `prev` `[2]`, the nominal's first command before this update (the weights of configs/drive.toml); NaN rollouts (a
    prediction went non-finite) cost infinity."""
    xy = poses[..., :2].astype(np.float64)
    start = np.broadcast_to(np.asarray(pose[:2], dtype=np.float64), (len(xy), 1, 2))
    v = np.linalg.norm(np.diff(np.concatenate([start, xy], axis=1), axis=1), axis=-1) / DT
    du = np.diff(np.concatenate([np.broadcast_to(prev, (len(cmds), 1, 2)), cmds], axis=1), axis=1)
    c = (w_path * distance_to_path(xy, path) ** 2 + w_speed * (v - speed) ** 2
         + w_effort * (cmds[..., 1] ** 2 + du[..., 0] ** 2) + w_steer_rate * du[..., 1] ** 2).sum(axis=1)
    c[~np.isfinite(c)] = np.inf
    return c


class Mppi:
    """configs/drive.toml's controller: perturbations correlated in time (AR(1), β),
    since steering chatter stalls a car in the simulator."""

    def __init__(self, horizon=10, samples=128, temperature=0.3, noise=(1.0, 0.1), beta=0.9, v_max=9.0,
                 w_max=1.0, seed=0):
        self.t, self.k, self.lam, self.beta = horizon, samples, temperature, beta
        self.sigma, self.v_max, self.w_max = np.array(noise), v_max, w_max
        self.rng = np.random.default_rng(seed)
        self.nominal = np.zeros((horizon, 2))

    def plan(self, model, history, pose, description, path, speed):
        n = self.rng.normal(size=(self.k, self.t, 2)) * self.sigma
        eps = np.empty_like(n)
        eps[:, 0] = n[:, 0]
        for j in range(1, self.t):
            eps[:, j] = self.beta * eps[:, j - 1] + np.sqrt(1 - self.beta**2) * n[:, j]
        eps[0] = 0.0  # the nominal itself is always a candidate
        cmds = self.nominal + eps
        cmds[..., 0] = np.clip(cmds[..., 0], 0.0, self.v_max)
        cmds[..., 1] = np.clip(cmds[..., 1], -self.w_max, self.w_max)
        poses = model.rollouts(history, cmds.astype(np.float32), description, pose=pose)
        c = costs(poses, cmds, pose, path, speed, self.nominal[0].copy())
        if not np.isfinite(c).any():
            raise RuntimeError("every rollout was non-finite")
        w = np.exp(-(c - c.min()) / self.lam)
        self.nominal = (w[:, None, None] * cmds).sum(axis=0) / w.sum()
        cmd = self.nominal[0].copy()
        self.nominal = np.concatenate([self.nominal[1:], self.nominal[-1:]])
        return cmd


def drive(model, sim, description, seconds=8.0, speed=7.0, samples=128, seed=0):
    """Pure pursuit for the first H steps (the model's history), then MPPI every step.
    Returns the driven poses `[N, 6]` and the cross-track errors of the MPPI part."""
    path = lane_change()
    poses, cmds = [sim.pose], []
    mppi = Mppi(horizon=model.horizon, samples=samples, seed=seed)
    errors = []
    for step in range(int(seconds / DT)):
        pose = poses[-1]
        if step < model.history:
            ahead = path[np.searchsorted(path[:, 0], pose[0] + 6.0).clip(0, len(path) - 1)]
            alpha = np.arctan2(ahead[1] - pose[1], ahead[0] - pose[0]) - pose[5]
            cmd = np.array([speed, 2 * speed * np.sin(alpha) / 6.0])
        else:
            history = zlik.history_from_poses(np.array(poses[-model.history - 1:]), np.array(cmds[-model.history:]))
            cmd = mppi.plan(model, history, pose, description, path, speed)
            errors.append(float(distance_to_path(pose[:2], path)))
        cmds.append(cmd)
        poses.append(sim.step(cmd))
        if sim.rolled_over:
            break
    return np.array(poses), np.array(errors)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", help="a trained ZLIK run folder (runs/quick/zlik)")
    ap.add_argument("--damage", default="broken_axle", help="the damage class the simulator draws")
    ap.add_argument("--tell", default=None, help="the description given to the model (default: the true one)")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--samples", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    model = zlik.Model.load(a.run, device="cpu")
    sim = zlik.Sim("test_fwd", a.damage, a.seed)
    told = a.tell if a.tell is not None else sim.description
    poses, errors = drive(model, sim, told, a.seconds, samples=a.samples, seed=a.seed)
    print(f"damage {a.damage}: {sim.description!r}\ntold: {told!r}")
    print(f"{len(poses) - 1} steps, x = {poses[-1, 0]:.1f} m; cross-track error mean {errors.mean():.3f} m, "
          f"max {errors.max():.3f} m")


if __name__ == "__main__":
    main()

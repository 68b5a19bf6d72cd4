#!/usr/bin/env python3
"""How visible is each damage class in raw driving? (RQ3's diagnosis, README "Reading RQ3")

For windows of H steps, two hand-made features — the mean speed-tracking error
|v_cmd − v| and the mean yaw-rate error |ω − ω_cmd| — and the AUC with which each
separates a damage class from `none` (0.5: invisible, 1: always visible). A class that
no simple feature separates gives the damage representation little to learn.

    .venv-py/bin/python scripts/class_signature.py datasets/quick/train_4wd_damaged [H]
"""
import sys

import numpy as np

import zlik


def auc(neg, pos):
    """P(a pos window scores above a neg one), by ranks (Mann–Whitney)."""
    ranks = np.concatenate([neg, pos]).argsort().argsort()
    return (ranks[len(neg):].sum() - len(pos) * (len(pos) - 1) / 2) / (len(neg) * len(pos))


def main():
    data = sys.argv[1]
    h = int(sys.argv[2]) if len(sys.argv) > 2 else 100
    rate = 20.0  # docs/data.md, "Conventions": 20 Hz; deltas are per step, in the body frame
    feats = {}
    for b in zlik.Dataset(data).windows(H=h, P=1, batch_size=8192, stride=5):
        x = b["history"]
        v_err = np.abs(x[:, :, 6] - x[:, :, 0] * rate).mean(1)
        yaw_err = np.abs((x[:, :, 5] * rate - x[:, :, 7]).mean(1))
        for c, f in zip(b["classes"], np.stack([v_err, yaw_err], 1)):
            feats.setdefault(c, []).append(f)
    if "none" not in feats:
        sys.exit(f"{data}: no `none` trials to compare with")
    none = np.array(feats.pop("none"))
    print(f"{data}: {len(none)} none windows of {h} steps")
    print(f"{'class':<24}{'windows':>8}{'AUC |v err|':>13}{'AUC |yaw err|':>15}")
    for c, f in sorted(feats.items()):
        f = np.array(f)
        print(f"{c:<24}{len(f):>8}{auc(none[:, 0], f[:, 0]):>13.3f}{auc(none[:, 1], f[:, 1]):>15.3f}")


if __name__ == "__main__":
    main()

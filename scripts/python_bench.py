#!/usr/bin/env python3
"""Predict latency of the Python package: batch 1 and batch 1024 (an MPPI
planner's batch), median of repeated calls, after a warm-up.

    .venv-py/bin/python scripts/python_bench.py runs/quick/zlik datasets/quick/test_fwd_test
"""
import sys
import time

import numpy as np

import zlik


def main():
    run, data = sys.argv[1], sys.argv[2]
    device = sys.argv[3] if len(sys.argv) > 3 else "cpu"
    m = zlik.Model.load(run, device=device)
    b = next(zlik.Dataset(data).windows(H=m.history, P=m.horizon, batch_size=1024, stride=3))
    desc = "the rear left half-shaft is snapped"
    z = m.embed(desc) if m.uses_damage else None
    for n in (1, 1024):
        h, u = b["history"][:n], b["future_cmds"][:n]
        m.predict(h, u, z)
        ts = []
        for _ in range(20 if n == 1 else 5):
            t0 = time.perf_counter()
            m.predict(h, u, z)
            ts.append(time.perf_counter() - t0)
        print(f"{m.kind} predict batch {n:>4} on {device}: median {1e3 * float(np.median(ts)):.1f} ms "
              f"(min {1e3 * min(ts):.1f})")
    t0 = time.perf_counter()
    m.embed("a sentence the table has never seen: the left rear damper leaks")
    print(f"embed of an unseen sentence (first call loads MiniLM): {1e3 * (time.perf_counter() - t0):.0f} ms")


if __name__ == "__main__":
    main()

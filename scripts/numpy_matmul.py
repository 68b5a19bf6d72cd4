"""Baseline for `zlik bench kernels`: f32 matmul GFLOP/s of numpy (OpenBLAS) at the sizes
given on the command line, one JSON object per line. Measured in the same run as ours."""
import json
import sys
import time

import numpy as np

for n in map(int, sys.argv[1:]):
    rng = np.random.default_rng(0)
    a = rng.random((n, n), dtype=np.float32)
    b = rng.random((n, n), dtype=np.float32)
    a @ b  # warm-up: thread pool start, page faults
    reps, t0 = 0, time.perf_counter()
    while reps < 3 or time.perf_counter() - t0 < 1.0:
        a @ b
        reps += 1
    dt = (time.perf_counter() - t0) / reps
    print(json.dumps({"n": n, "gflops": 2 * n**3 / dt / 1e9, "numpy": np.__version__}), flush=True)

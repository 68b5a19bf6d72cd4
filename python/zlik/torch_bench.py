"""The benchmark figures (benches/README.md) in eager PyTorch (`zlik bench figure` is the Rust
twin): train steps, VICReg steps and predictions of `torch_ref`'s models, and the MPPI
rollouts of `zlik bench plan`. Run through `python python/zlik/torch_ref.py bench …`.
"""
import json
import statistics
import time

import torch
import torch.nn.functional as F

try:  # imported as zlik.torch_bench (the installed package)
    from .torch_ref import TextHead, TrajectoryEncoder, Zlik, vicreg, zlik_config
except ImportError:  # imported by torch_ref.py run as a script, its sibling
    from torch_ref import TextHead, TrajectoryEncoder, Zlik, vicreg, zlik_config

# --- the benchmark figures (benches/README.md; `zlik bench figure` is the Rust twin) -------------

FIGURES = ("quick-train", "paper-train", "vicreg", "quick-predict", "paper-predict")


def vmhwm_kb():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    return 0


def make_step(figure):
    g = torch.Generator().manual_seed(9)

    def randn(*s):
        return torch.randn(*s, generator=g)

    if figure == "vicreg":
        text, traj = TextHead(768), TrajectoryEncoder()
        tau, sent = randn(64, 200, 8), randn(64, 768)
        params = list(text.parameters()) + list(traj.parameters())
        opt = torch.optim.AdamW(params, lr=5e-4, weight_decay=0.03)

        def step():
            opt.zero_grad(set_to_none=True)
            vicreg(traj(tau), text(sent)).backward()
            torch.nn.utils.clip_grad_norm_(params, 1.0)
            opt.step()

        return step
    config, kind = figure.split("-")
    c = zlik_config(config)
    model = Zlik(c)
    b = 64 if kind == "train" else (1024 if config == "quick" else 1)
    h, u, z = randn(b, c["history"], c["channels"]), randn(b, c["horizon"], 2), randn(b, c["damage_dim"])
    if kind == "train":
        y = randn(b, c["horizon"], c["out_channels"])
        opt = torch.optim.AdamW(model.parameters(), lr=5e-4, weight_decay=0.03)

        def step():
            opt.zero_grad(set_to_none=True)
            F.mse_loss(model(h, u, z), y).backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()

        return step
    model.eval()

    def predict():
        with torch.inference_mode():
            model(h, u, z).numpy()

    return predict


def bench(figure, reps, warmup):
    step = make_step(figure)
    for _ in range(warmup):
        step()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        step()
        times.append(time.perf_counter() - t0)
    return {
        "figure": figure,
        "impl": f"pytorch {torch.__version__} eager ({torch.get_num_threads()} threads)",
        "median_s": statistics.median(times),
        "min_s": min(times),
        "times_s": times,
        "vmhwm_kb": vmhwm_kb(),
    }


def plan_rollouts(model, history, cmds, z, horizon):
    """The planner call of `zlik bench plan` in eager PyTorch: K sequences [K, T, 2] from
    one history [H, 8], one model call per P steps, the window sliding over predicted
    deltas and the commands; returns the deltas [K, T, 6] (pose integration is the same
    cheap host loop on both sides and is left out here)."""
    k, t, _ = cmds.shape
    h = history.expand(k, -1, -1).contiguous()
    zk = z.expand(k, -1)
    out = []
    with torch.inference_mode():
        for start in range(0, t, horizon):
            idx = torch.clamp(torch.arange(start, start + horizon), max=t - 1)
            fut = cmds[:, idx]
            d = model(h, fut, zk)
            out.append(d)
            h = torch.cat([h, torch.cat([d, fut], dim=2)], dim=1)[:, -history.shape[0]:]
    return torch.cat(out, dim=1)[:, :t]


def bench_plan(args):
    model = Zlik(zlik_config(args.config)).eval()
    c = zlik_config(args.config)
    history = torch.randn(c["history"], 8) * 0.5
    z = torch.randn(1, c["damage_dim"]) * 0.1
    for t in args.horizons:
        for k in args.samples:
            cmds = torch.randn(k, t, 2)
            plan_rollouts(model, history, cmds, z, c["horizon"])
            times = []
            for _ in range(args.reps):
                t0 = time.perf_counter()
                plan_rollouts(model, history, cmds, z, c["horizon"])
                times.append(time.perf_counter() - t0)
            print(json.dumps({"impl": f"pytorch {torch.__version__} eager ({torch.get_num_threads()} threads)",
                              "config": args.config, "k": k, "t": t, "ms": 1e3 * statistics.median(times)}))



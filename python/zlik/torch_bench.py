"""The benchmark figures (benches/README.md) in eager PyTorch (`zlik bench figure` is the Rust
twin): train steps, VICReg steps and predictions of `torch_ref`'s models, and the MPPI
rollouts of `zlik bench plan`. Run through `python python/zlik/torch_ref.py bench …`.

`--compile` runs the same modules under `torch.compile` (inductor; on the CPU it needs only
the system C++ compiler). Compilation happens in the warm-up calls, whose time is reported
apart (`warmup_s`), so the timed calls measure the compiled code alone.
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


def impl_name(compiled):
    mode = "torch.compile (inductor)" if compiled else "eager"
    return f"pytorch {torch.__version__} {mode} ({torch.get_num_threads()} threads)"


def no_grad(compiled):
    """Eager PyTorch's fastest inference context; torch.compile'd code gets no_grad
    (inference-mode tensors and compiled graphs do not always mix)."""
    return torch.no_grad() if compiled else torch.inference_mode()


def make_step(figure, compiled=False):
    g = torch.Generator().manual_seed(9)
    fast = torch.compile if compiled else (lambda m: m)

    def randn(*s):
        return torch.randn(*s, generator=g)

    if figure == "vicreg":
        text, traj = TextHead(768), TrajectoryEncoder()
        tau, sent = randn(64, 200, 8), randn(64, 768)
        params = list(text.parameters()) + list(traj.parameters())
        opt = torch.optim.AdamW(params, lr=5e-4, weight_decay=0.03)
        loss = fast(lambda tau, sent: vicreg(traj(tau), text(sent)))

        def step():
            opt.zero_grad(set_to_none=True)
            loss(tau, sent).backward()
            torch.nn.utils.clip_grad_norm_(params, 1.0)
            opt.step()

        return step
    config, kind = figure.split("-")
    c = zlik_config(config)
    model = Zlik(c)
    run = fast(model)
    b = 64 if kind == "train" else (1024 if config == "quick" else 1)
    h, u, z = randn(b, c["history"], c["channels"]), randn(b, c["horizon"], 2), randn(b, c["damage_dim"])
    if kind == "train":
        y = randn(b, c["horizon"], c["out_channels"])
        opt = torch.optim.AdamW(model.parameters(), lr=5e-4, weight_decay=0.03)

        def step():
            opt.zero_grad(set_to_none=True)
            F.mse_loss(run(h, u, z), y).backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()

        return step
    model.eval()

    def predict():
        with no_grad(compiled):
            run(h, u, z).numpy()

    return predict


def bench(figure, reps, warmup, compiled=False):
    step = make_step(figure, compiled)
    t0 = time.perf_counter()
    for _ in range(warmup):
        step()
    warmup_s = time.perf_counter() - t0
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        step()
        times.append(time.perf_counter() - t0)
    return {
        "figure": figure,
        "impl": impl_name(compiled),
        "compiled": compiled,
        "warmup_s": warmup_s,
        "median_s": statistics.median(times),
        "min_s": min(times),
        "times_s": times,
        "vmhwm_kb": vmhwm_kb(),
    }


def plan_rollouts(model, history, cmds, z, horizon, shared=None, compiled=False):
    """The planner call of `zlik bench plan` in PyTorch: K sequences [K, T, 2] from one
    history [H, 8], one model call per P steps, the window sliding over predicted deltas
    and the commands; returns the deltas [K, T, 6] (pose integration is the same cheap host
    loop on both sides and is left out here). With `shared` (a function of (history [1, H,
    8], commands [K, P, 2], z [1, damage_dim])), the first call encodes the one history once
    for all K samples, as zlik-rs's planner does."""
    k, t, _ = cmds.shape
    h = history.expand(k, -1, -1).contiguous()
    zk = z.expand(k, -1)
    out = []
    with no_grad(compiled):
        for start in range(0, t, horizon):
            idx = torch.clamp(torch.arange(start, start + horizon), max=t - 1)
            fut = cmds[:, idx]
            d = shared(history[None], fut, z) if start == 0 and shared else model(h, fut, zk)
            out.append(d)
            h = torch.cat([h, torch.cat([d, fut], dim=2)], dim=1)[:, -history.shape[0]:]
    return torch.cat(out, dim=1)[:, :t]


def bench_plan(args):
    """One JSON line per (K, T) and path: per-sample encoding (the model as written) and
    the shared encoder, eager or (`--compile`) under torch.compile."""
    c = zlik_config(args.config)
    model = Zlik(c).eval()
    history = torch.randn(c["history"], 8) * 0.5
    z = torch.randn(1, c["damage_dim"]) * 0.1
    fast = torch.compile if args.compile else (lambda f: f)
    per_sample = fast(model)
    shared = fast(lambda h, u, z: model.decode(model.encode(h, z), u))
    for t in args.horizons:
        for k in args.samples:
            cmds = torch.randn(k, t, 2)
            for name, call in (("shared", shared), ("per-sample", None)):
                t0 = time.perf_counter()
                for _ in range(2):  # compiles (a new K is a new shape), then runs warm
                    plan_rollouts(per_sample, history, cmds, z, c["horizon"], call, args.compile)
                warmup_s = time.perf_counter() - t0
                times = []
                for _ in range(args.reps):
                    t0 = time.perf_counter()
                    plan_rollouts(per_sample, history, cmds, z, c["horizon"], call, args.compile)
                    times.append(time.perf_counter() - t0)
                print(json.dumps({"impl": impl_name(args.compile), "compiled": args.compile,
                                  "encoder": name, "config": args.config, "k": k, "t": t,
                                  "ms": 1e3 * statistics.median(times), "min_ms": 1e3 * min(times),
                                  "warmup_s": warmup_s}), flush=True)

"""PyTorch reference of ZLIK (docs/method.md step 3) and of the VICReg pair (docs/method.md step 2), written
from docs/method.md, independently of the Rust code, in plain eager PyTorch.

It is the baseline of `scripts/bench_vs_torch.sh` and the independent
implementation that checkpoints are checked against. The modules follow the authors'
released code (Crossformer's FullAttention: einsum, softmax, dropout on the weights;
`nn.TransformerEncoderLayer` for h_zeta), so the timing is what a PyTorch user of the
paper's code gets.

Parameter names: `state_dict()` keys follow the module tree (`encoder.1.tsa.time_attn.q.weight`,
`decoder.3.head.bias`, ...): a format-2 zlik checkpoint stores exactly these keys under
`model.`. `rust_param_order(model)` lists them in the Rust module order, which is how a
format-1 checkpoint's `param.0 … param.N` line up with them.

This file is run as a script (`python python/zlik/torch_ref.py bench FIGURE`), so it
never imports the compiled `zlik` package; the benchmark figures live beside it in
`torch_bench.py`.
"""
import argparse
import json
import math
import sys

import torch
import torch.nn.functional as F
from torch import nn

# --- configs (configs/{quick,paper}.toml, [zlik]) -------------------------------------

ZLIK_CONFIGS = {
    "quick": dict(d_model=64, d_ff=128, heads=2),
    "paper": dict(d_model=256, d_ff=512, heads=4),
}
ZLIK_COMMON = dict(channels=8, out_channels=6, command_dim=2, history=40, horizon=10,
                   seg_len=4, router=10, e_layers=3, dropout=0.2, damage_dim=128)


def zlik_config(name):
    return {**ZLIK_COMMON, **ZLIK_CONFIGS[name]}


# --- ZLIK -------------------------------------------------------------------------------


class Attention(nn.Module):
    """Separate Q, K, V, O Linear(d→d); softmax(QKᵀ/√dh) with dropout on the weights."""

    def __init__(self, d, heads, dropout):
        super().__init__()
        self.q, self.k, self.v, self.o = (nn.Linear(d, d) for _ in range(4))
        self.heads = heads
        self.drop = nn.Dropout(dropout)

    def forward(self, xq, xkv, q=None):
        b, lq, d = xq.shape if q is None else q.shape
        lk, h = xkv.shape[1], self.heads
        q = (self.q(xq) if q is None else q).view(b, lq, h, d // h)
        k = self.k(xkv).view(b, lk, h, d // h)
        v = self.v(xkv).view(b, lk, h, d // h)
        scores = torch.einsum("blhe,bshe->bhls", q, k)
        a = self.drop(torch.softmax(scores / math.sqrt(d // h), dim=-1))
        out = torch.einsum("bhls,bshd->blhd", a, v).reshape(b, lq, d)
        return self.o(out)


class Mlp(nn.Module):
    def __init__(self, d, hidden):
        super().__init__()
        self.l1, self.l2 = nn.Linear(d, hidden), nn.Linear(hidden, d)

    def forward(self, x):
        return self.l2(F.gelu(self.l1(x)))


class Tsa(nn.Module):
    """Two-Stage Attention on [B, D, L, d]: time stage, then the router dimension stage."""

    def __init__(self, segments, router, d, d_ff, heads, dropout):
        super().__init__()
        self.router = nn.Parameter(torch.randn(segments, router, d))
        self.time_attn = Attention(d, heads, dropout)
        self.sender = Attention(d, heads, dropout)
        self.receiver = Attention(d, heads, dropout)
        self.norm1, self.norm2, self.norm3, self.norm4 = (nn.LayerNorm(d) for _ in range(4))
        self.mlp1, self.mlp2 = Mlp(d, d_ff), Mlp(d, d_ff)
        self.drop = nn.Dropout(dropout)

    def forward(self, x):
        b, dims, l, d = x.shape
        t = x.reshape(b * dims, l, d)
        t = self.norm1(t + self.drop(self.time_attn(t, t)))
        t = self.norm2(t + self.drop(self.mlp1(t)))
        dim_in = t.reshape(b, dims, l, d).permute(0, 2, 1, 3).reshape(b * l, dims, d)
        c = self.router.shape[1]
        # The router is shared by all samples: its queries are projected once per layer.
        q = self.sender.q(self.router).unsqueeze(0).expand(b, l, c, d).reshape(b * l, c, d)
        buffer = self.sender(None, dim_in, q=q)
        recv = self.receiver(dim_in, buffer)
        y = self.norm3(dim_in + self.drop(recv))
        y = self.norm4(y + self.drop(self.mlp2(y)))
        return y.reshape(b, l, dims, d).permute(0, 2, 1, 3)


class SegMerge(nn.Module):
    def __init__(self, d):
        super().__init__()
        self.norm, self.proj = nn.LayerNorm(2 * d), nn.Linear(2 * d, d)

    def forward(self, x):
        b, dims, l, d = x.shape
        if l % 2 == 1:
            x = torch.cat([x, x[:, :, -1:]], dim=2)
            l += 1
        return self.proj(self.norm(x.reshape(b, dims, l // 2, 2 * d)))


class EncoderBlock(nn.Module):
    def __init__(self, merge, segments, c):
        super().__init__()
        d = c["d_model"]
        self.merge = SegMerge(d) if merge else None
        self.tsa = Tsa(segments, c["router"], d, c["d_ff"], c["heads"], c["dropout"])

    def forward(self, x):
        return self.tsa(self.merge(x) if self.merge is not None else x)


class DecoderLayer(nn.Module):
    def __init__(self, lo, c):
        super().__init__()
        d = c["d_model"]
        self.tsa = Tsa(lo, c["router"], d, c["d_ff"], c["heads"], c["dropout"])
        self.cross = Attention(d, c["heads"], c["dropout"])
        self.norm1, self.norm2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.mlp = Mlp(d, d)  # the decoder MLP is d_model wide (docs/method.md step 3)
        self.head = nn.Linear(d, c["seg_len"])
        self.drop = nn.Dropout(c["dropout"])


class Zlik(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.c = c
        d, sl = c["d_model"], c["seg_len"]
        l = c["history"] // sl
        mem = [l, l]
        for _ in range(1, c["e_layers"]):
            mem.append((mem[-1] + 1) // 2)
        lo = -(-c["horizon"] // sl)
        self.seg_embed = nn.Linear(sl, d)
        self.enc_pos = nn.Parameter(torch.randn(1, c["channels"], l, d))
        self.damage_proj = nn.Linear(c["damage_dim"], d)
        self.pre_norm = nn.LayerNorm(d)
        self.encoder = nn.ModuleList(EncoderBlock(i > 0, mem[i + 1], c) for i in range(c["e_layers"]))
        self.dec_pos = nn.Parameter(torch.randn(1, c["channels"], lo, d))
        self.cmd_embed = nn.Linear(sl * c["command_dim"], d)
        self.decoder = nn.ModuleList(DecoderLayer(lo, c) for _ in range(c["e_layers"] + 1))

    def forward(self, history, future_cmds, z):
        return self.decode(self.encode(history, z), future_cmds)

    def encode(self, history, z):
        """The memories [B, D, L_m, d]: the embedding and each encoder block's output."""
        c = self.c
        b, dims, sl, d = history.shape[0], c["channels"], c["seg_len"], c["d_model"]
        l = c["history"] // sl
        segs = history.permute(0, 2, 1).reshape(b, dims, l, sl)
        x = self.pre_norm(self.seg_embed(segs) + self.enc_pos + self.damage_proj(z).view(b, 1, 1, d))
        memories = [x]
        for block in self.encoder:
            x = block(x)
            memories.append(x)
        return memories

    def decode(self, memories, future_cmds):
        """The decoder; memories of batch 1 are broadcast to the commands' B (one history
        shared by K planning samples, as `zlik bench plan` does)."""
        c = self.c
        b, dims, sl, d = future_cmds.shape[0], c["channels"], c["seg_len"], c["d_model"]
        lo = self.dec_pos.shape[2]
        pad = lo * sl - c["horizon"]
        cmds = torch.cat([future_cmds, future_cmds[:, -1:].expand(b, pad, -1)], dim=1)
        cmds = cmds.reshape(b, lo, sl * c["command_dim"])
        q = (self.dec_pos + self.cmd_embed(cmds).view(b, 1, lo, d)).expand(b, dims, lo, d)
        forecast = 0
        for layer, mem in zip(self.decoder, memories):
            q = layer.tsa(q)
            qf = q.reshape(b * dims, lo, d)
            kv = mem.expand(b, -1, -1, -1).reshape(b * dims, mem.shape[2], d)
            y = layer.norm1(qf + layer.drop(layer.cross(qf, kv)))
            y = layer.norm2(y + layer.mlp(y))
            forecast = forecast + layer.head(y)
            q = y.reshape(b, dims, lo, d)
        steps = forecast.reshape(b, dims, lo * sl).permute(0, 2, 1)
        return steps[:, : c["horizon"], : c["out_channels"]]


# --- the baselines (docs/method.md step 4), token-per-timestep, post-LN with ReLU FFNs -----------------


class TokenEncoderLayer(nn.Module):
    """torch.nn.TransformerEncoderLayer's function, with zlik-rs's names (attn.{q,k,v,o},
    ffn1, ffn2) so a checkpoint loads strictly without a mapping."""

    def __init__(self, d, heads, d_ff, dropout):
        super().__init__()
        self.attn = Attention(d, heads, dropout)
        self.norm1, self.norm2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.ffn1, self.ffn2 = nn.Linear(d, d_ff), nn.Linear(d_ff, d)
        self.drop = nn.Dropout(dropout)

    def forward(self, x):
        x = self.norm1(x + self.drop(self.attn(x, x)))
        return self.norm2(x + self.drop(self.ffn2(self.drop(F.relu(self.ffn1(x))))))


class TokenDecoderLayer(nn.Module):
    """torch.nn.TransformerDecoderLayer's function (self-attention, cross-attention, FFN)."""

    def __init__(self, d, heads, d_ff, dropout):
        super().__init__()
        self.self_attn, self.cross = Attention(d, heads, dropout), Attention(d, heads, dropout)
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.ffn1, self.ffn2 = nn.Linear(d, d_ff), nn.Linear(d_ff, d)
        self.drop = nn.Dropout(dropout)

    def forward(self, x, mem):
        x = self.norm1(x + self.drop(self.self_attn(x, x)))
        x = self.norm2(x + self.drop(self.cross(x, mem)))
        return self.norm3(x + self.drop(self.ffn2(self.drop(F.relu(self.ffn1(x))))))


class TokenTransformer(nn.Module):
    """CleanTransformer (`damage_dim=None`) or Monolithic (W z_x as a first encoder token)."""

    def __init__(self, t, history, horizon, damage_dim=None, channels=8, cmd=2, out=6):
        super().__init__()
        d, extra = t["d_model"], int(damage_dim is not None)
        args = (d, t["heads"], t["d_ff"], t["dropout"])
        self.state_in = nn.Linear(channels, d)
        self.enc_pos = nn.Parameter(torch.randn(1, history + extra, d) * 0.02)
        self.damage_in = nn.Linear(damage_dim, d) if damage_dim else None
        self.encoder = nn.ModuleList(TokenEncoderLayer(*args) for _ in range(t["enc_layers"]))
        self.cmd_in = nn.Linear(cmd, d)
        self.dec_pos = nn.Parameter(torch.randn(1, horizon, d) * 0.02)
        self.decoder = nn.ModuleList(TokenDecoderLayer(*args) for _ in range(t["dec_layers"]))
        self.head = nn.Linear(d, out)
        self.drop = nn.Dropout(t["dropout"])

    def forward(self, history, future_cmds, z=None):
        x = self.state_in(history)
        if self.damage_in is not None:
            x = torch.cat([self.damage_in(z).unsqueeze(1), x], dim=1)
        mem = self.drop(x + self.enc_pos)
        for layer in self.encoder:
            mem = layer(mem)
        q = self.cmd_in(future_cmds) + self.dec_pos
        for layer in self.decoder:
            q = layer(q, mem)
        return self.head(q)


class AnyCar(nn.Module):
    """A decoder whose memory interleaves each history step's state and command token."""

    def __init__(self, t, history, horizon, pose=6, cmd=2):
        super().__init__()
        d = t["d_model"]
        self.state_in, self.cmd_mem_in = nn.Linear(pose, d), nn.Linear(cmd, d)
        self.mem_pos = nn.Parameter(torch.randn(1, 2 * history, d) * 0.02)
        self.cmd_in = nn.Linear(cmd, d)
        self.dec_pos = nn.Parameter(torch.randn(1, horizon, d) * 0.02)
        self.decoder = nn.ModuleList(
            TokenDecoderLayer(d, t["heads"], t["d_ff"], t["dropout"]) for _ in range(t["dec_layers"]))
        self.head = nn.Linear(d, pose)
        self.drop = nn.Dropout(t["dropout"])

    def forward(self, history, future_cmds, z=None):
        b, h, _ = history.shape
        s, u = self.state_in(history[..., :6]), self.cmd_mem_in(history[..., 6:])
        mem = self.drop(torch.stack([s, u], dim=2).reshape(b, 2 * h, -1) + self.mem_pos)
        q = self.cmd_in(future_cmds) + self.dec_pos
        for layer in self.decoder:
            q = layer(q, mem)
        return self.head(q)


def model_for(kind, cfg):
    """The reference module of a zlik model kind, from a run's config (TOML as a dict)."""
    z = {**ZLIK_COMMON, **cfg["zlik"]}
    h, p = z["history"], z["horizon"]
    if kind == "zlik":
        return Zlik(z)
    if kind in ("clean", "monolithic", "monolithic-large"):
        section = kind.replace("-", "_")
        return TokenTransformer(cfg[section], h, p, None if kind == "clean" else z["damage_dim"])
    if kind == "anycar":
        return AnyCar(cfg["anycar"], h, p)
    sys.exit(f"no reference for model kind {kind!r}")


def rust_param_order(model):
    """State-dict names in zlik-rs's `params()` order. Within a module the registration
    orders agree; only `Zlik`'s own tensors (`enc_pos`, `dec_pos`), which PyTorch yields
    before every submodule's, sit elsewhere in the Rust list."""
    names = [n for n, _ in model.named_parameters()]
    tops = ["seg_embed", "enc_pos", "damage_proj", "pre_norm", "encoder", "dec_pos", "cmd_embed", "decoder"]
    order = [n for t in tops for n in names if n == t or n.startswith(t + ".")]
    assert sorted(order) == sorted(names), "a top-level module is missing from rust_param_order"
    return order


def load_zlik_weights(model, ck):
    """Load a zlik checkpoint into `model`. Format 2 names the tensors as this module's
    `state_dict()` under `model.`, so it loads with `strict=True`; format 1 (`param.i`)
    is matched by `rust_param_order`. Every shape is checked either way."""
    if any(k.startswith("model.") for k in ck):
        sd = {k[len("model."):]: v for k, v in ck.items() if k.startswith("model.")}
        model.load_state_dict(sd, strict=True)
        return
    params = dict(model.named_parameters())
    with torch.no_grad():
        for i, name in enumerate(rust_param_order(model)):
            src, p = ck[f"param.{i}"], params[name]
            if src.shape != p.shape:
                sys.exit(f"param.{i} ({name}): checkpoint shape {tuple(src.shape)} vs reference {tuple(p.shape)}")
            p.copy_(src)


# --- VICReg pair (docs/method.md step 2) ------------------------------------------------------------


class TextHead(nn.Module):
    def __init__(self, dim, out=128):
        super().__init__()
        self.l1, self.bn1 = nn.Linear(dim, 256), nn.BatchNorm1d(256)
        self.l2, self.bn2 = nn.Linear(256, 256), nn.BatchNorm1d(256)
        self.l3 = nn.Linear(256, out)

    def forward(self, e):
        h = F.relu(self.bn1(self.l1(e)))
        return self.l3(F.relu(self.bn2(self.l2(h))))


class TrajectoryEncoder(nn.Module):
    def __init__(self, channels=8, history=200, d=128, heads=8, d_ff=512, layers=3, out=128, dropout=0.2):
        super().__init__()
        self.input = nn.Linear(channels, d)
        self.pos = nn.Parameter(torch.randn(1, history, d) * 0.02)
        layer = nn.TransformerEncoderLayer(d, heads, d_ff, dropout, batch_first=True)
        self.layers = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.proj1, self.proj_bn, self.proj2 = nn.Linear(d, d), nn.BatchNorm1d(d), nn.Linear(d, out)
        self.drop = nn.Dropout(dropout)

    def forward(self, tau):
        x = self.layers(self.drop(self.input(tau) + self.pos))
        return self.proj2(F.relu(self.proj_bn(self.proj1(x.mean(1)))))


def trajectory_state_from_zlik(sd):
    """zlik-rs's h_zeta names -> this TrajectoryEncoder's. Ours keeps separate q/k/v/o
    Linears per layer (`layers.i.attn.q.weight`); nn.TransformerEncoderLayer fuses them
    as `self_attn.in_proj_weight` = cat(q, k, v) and names the FFN linear1/linear2."""
    out = {}
    for k, v in sd.items():
        parts = k.split(".")
        if parts[0] != "layers":
            out[k] = v
            continue
        i, rest = parts[1], ".".join(parts[2:])
        pre = f"layers.layers.{i}."
        if rest.startswith("attn.o."):
            out[pre + "self_attn.out_proj." + rest[len("attn.o."):]] = v
        elif rest.startswith("attn."):
            continue  # q, k, v: fused below
        else:
            out[pre + rest.replace("ffn1.", "linear1.").replace("ffn2.", "linear2.")] = v
    layers = {k.split(".")[1] for k in sd if k.startswith("layers.")}
    for i in layers:
        for kind in ("weight", "bias"):
            qkv = [sd[f"layers.{i}.attn.{x}.{kind}"] for x in "qkv"]
            out[f"layers.layers.{i}.self_attn.in_proj_{kind}"] = torch.cat(qkv, 0)
    return out


def load_vicreg_weights(text_head, trajectory, ck):
    """A zlik pre-training checkpoint into the pair, both strictly: `text_head.` by name,
    `trajectory.` through `trajectory_state_from_zlik`."""
    def under(prefix):
        return {k[len(prefix):]: v for k, v in ck.items() if k.startswith(prefix)}

    text_head.load_state_dict(under("text_head."), strict=True)
    if trajectory is not None:
        trajectory.load_state_dict(trajectory_state_from_zlik(under("trajectory.")), strict=True)


def vicreg(za, zb, inv=25.0, var=10.0, cov=0.1):
    def variance(z):
        return F.relu(1 - torch.sqrt(z.var(dim=0) + 1e-4)).mean()

    def covariance(z):
        n, k = z.shape
        zc = z - z.mean(0)
        c = zc.T @ zc / (n - 1)
        return (c.pow(2).sum() - torch.diagonal(c).pow(2).sum()) / k

    return inv * F.mse_loss(za, zb) + var * (variance(za) + variance(zb)) + cov * (covariance(za) + covariance(zb))


def parity(args):
    """Raw windows through the reference with a checkpoint's weights vs zlik-rs's output."""
    import numpy as np
    from safetensors import safe_open

    with safe_open(args.checkpoint, "pt") as f:
        meta = f.metadata()
        ck = {k: f.get_tensor(k) for k in f.keys()}
    import tomllib

    kind = meta.get("kind", "zlik")
    model = model_for(kind, tomllib.loads(meta["config"]))
    if kind == "zlik":
        load_zlik_weights(model, ck)  # format 1 too
    else:
        model.load_state_dict({k[6:]: v for k, v in ck.items() if k.startswith("model.")}, strict=True)
    model.eval()
    norm = json.loads(meta["normalizer"])
    mean, std = torch.tensor(norm["mean"]), torch.tensor(norm["std"])
    io = np.load(args.io)
    h = (torch.from_numpy(io["history"]).double() - mean) / std
    u = (torch.from_numpy(io["future_cmds"]).double() - mean[6:8]) / std[6:8]
    with torch.inference_mode():
        y = model(h.float(), u.float(), torch.from_numpy(io["z"]).float()).double()
    y = (y * std[:6] + mean[:6]).numpy()
    ours = io["ours"].astype(np.float64)
    # Compare on normalised outputs (the scale the 1e-5 criterion is stated in).
    diff = np.abs((y - ours) / std[:6].numpy())
    i = np.unravel_index(diff.argmax(), diff.shape)
    print(f"{kind}: torch_ref vs zlik-rs on {ours.shape[0]} windows: max |Δ| {diff.max():.2e} (normalised units) "
          f"at window {i[0]}, step {i[1]}, channel {i[2]}; mean |Δ| {diff.mean():.2e}")
    sys.exit(0 if diff.max() < args.atol else 1)


def vicreg_parity(args):
    """A pre-training checkpoint's frozen text head (BatchNorm in eval mode) over a
    sentence table vs zlik-rs's z_x table made from the same two files."""
    import tomllib
    from safetensors import safe_open

    with safe_open(args.checkpoint, "pt") as f:
        meta = f.metadata()
        ck = {k: f.get_tensor(k) for k in f.keys()}
    cfg = tomllib.loads(meta["config"])
    v = cfg["vicreg"]
    z_cfg = cfg["zlik"]
    dim = ck["text_head.l1.weight"].shape[1]
    head = TextHead(dim, v["out"])
    traj = TrajectoryEncoder(z_cfg["channels"], v["history"], v["d_model"], v["heads"], v["d_ff"],
                             v["layers"], v["out"], v["dropout"])
    load_vicreg_weights(head, traj, ck)
    head.eval()
    with safe_open(args.sentences, "pt") as f:
        e, sentences = f.get_tensor("embeddings"), json.loads(f.metadata()["sentences"])
    with safe_open(args.z, "pt") as f:
        z, z_sentences = f.get_tensor("embeddings"), json.loads(f.metadata()["sentences"])
    row = {s: i for i, s in enumerate(sentences)}
    with torch.inference_mode():
        ours = head(e[[row[s] for s in z_sentences]])
    diff = (ours - z).abs()
    tracked = int(ck["text_head.bn1.num_batches_tracked"])
    print(f"torch_ref TextHead vs zlik-rs z_x on {z.shape[0]} sentences: max |Δ| {diff.max():.2e}, "
          f"mean {diff.mean():.2e}; both loaded strictly (text_head.bn1.num_batches_tracked = {tracked})")
    sys.exit(0 if diff.max() < args.atol else 1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("bench", help="time one figure; prints one JSON line")
    b.add_argument("figure", choices=("quick-train", "paper-train", "vicreg", "quick-predict", "paper-predict"))
    b.add_argument("--reps", type=int, default=10)
    b.add_argument("--warmup", type=int, default=2)
    b.add_argument("--threads", type=int, default=2)
    b.add_argument("--compile", action="store_true", help="under torch.compile (inductor)")
    p = sub.add_parser("params", help="parameter count of a ZLIK config")
    p.add_argument("--config", choices=ZLIK_CONFIGS, default="paper")
    q = sub.add_parser("parity", help="compare with zlik-rs's predictions (scripts/torch_parity.sh)")
    q.add_argument("--checkpoint", required=True)
    q.add_argument("--io", required=True, help=".npz with history, future_cmds, z, ours")
    q.add_argument("--atol", type=float, default=1e-4)
    r = sub.add_parser("vicreg-parity", help="the text head vs zlik-rs's z_x table")
    r.add_argument("--checkpoint", required=True, help="a pre-training run's best.safetensors")
    r.add_argument("--sentences", required=True, help="the sentence table it was trained on")
    r.add_argument("--z", required=True, help="zlik embed-damage's output for that table")
    r.add_argument("--atol", type=float, default=1e-4)
    bp = sub.add_parser("bench-plan", help="`zlik bench plan`'s rollouts in PyTorch (JSON lines)")
    bp.add_argument("--config", choices=ZLIK_CONFIGS, default="quick")
    bp.add_argument("--samples", type=int, nargs="+", default=[128, 256, 1024])
    bp.add_argument("--horizons", type=int, nargs="+", default=[10, 20])
    bp.add_argument("--reps", type=int, default=3)
    bp.add_argument("--threads", type=int, default=2)
    bp.add_argument("--compile", action="store_true", help="under torch.compile (inductor)")
    args = ap.parse_args()
    torch.manual_seed(0)
    if args.cmd in ("bench", "bench-plan"):
        import torch_bench  # a sibling file: this one runs as a script
    if args.cmd == "bench":
        torch.set_num_threads(args.threads)
        print(json.dumps(torch_bench.bench(args.figure, args.reps, args.warmup, args.compile)))
    elif args.cmd == "params":
        print(sum(p.numel() for p in Zlik(zlik_config(args.config)).parameters()))
    elif args.cmd == "bench-plan":
        torch.set_num_threads(args.threads)
        torch_bench.bench_plan(args)
    elif args.cmd == "vicreg-parity":
        vicreg_parity(args)
    else:
        parity(args)


if __name__ == "__main__":
    main()

"""Writes kernels_tests/fixtures/torch_golden/: a tiny ZLIK, the three baselines and the
text head h_sigma made by the PyTorch reference (python/zlik/torch_ref.py) — each
state_dict as PyTorch saves it, fixed inputs and the outputs torch computes — so CI
checks without torch that zlik-rs loads PyTorch weights by name (BatchNorm's int64
num_batches_tracked included) and computes the same function
(kernels_tests/checkpoint_format.rs).

    .venv-torch/bin/python scripts/torch_golden.py
"""
import json
import os
import sys

import torch
from safetensors.torch import save_file

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "python", "zlik"))
import torch_ref  # noqa: E402

CONFIG = {**torch_ref.ZLIK_COMMON, "history": 16, "horizon": 6, "router": 3, "e_layers": 2,
          "d_model": 16, "d_ff": 24, "heads": 2}

torch.manual_seed(15)
model = torch_ref.Zlik(CONFIG).eval()
with torch.no_grad():  # the default init leaves biases and norms trivial: perturb all
    for p in model.parameters():
        p.add_(0.05 * torch.randn_like(p))
g = torch.Generator().manual_seed(7)
b = 3
io = {
    "history": torch.randn(b, CONFIG["history"], CONFIG["channels"], generator=g),
    "future_cmds": torch.randn(b, CONFIG["horizon"], CONFIG["command_dim"], generator=g),
    "z": torch.randn(b, CONFIG["damage_dim"], generator=g),
}
with torch.no_grad():
    io["out"] = model(io["history"], io["future_cmds"], io["z"]).contiguous()
out = os.path.join(os.path.dirname(__file__), "..", "kernels_tests", "fixtures", "torch_golden")
os.makedirs(out, exist_ok=True)
save_file({k: v.contiguous() for k, v in model.state_dict().items()}, os.path.join(out, "zlik_state_dict.safetensors"))
save_file(io, os.path.join(out, "io.safetensors"), metadata={"config": json.dumps(CONFIG), "torch": torch.__version__})
print(f"{len(model.state_dict())} tensors, outputs {tuple(io['out'].shape)} -> {out}")

# The baselines at tiny widths, on the same inputs (configs/*.toml's [clean] layout).
TOKEN = {"d_model": 16, "heads": 2, "d_ff": 24, "enc_layers": 2, "dec_layers": 2, "dropout": 0.1}
h, p = CONFIG["history"], CONFIG["horizon"]
baselines = {
    "clean": torch_ref.TokenTransformer(TOKEN, h, p),
    "monolithic": torch_ref.TokenTransformer(TOKEN, h, p, CONFIG["damage_dim"]),
    "anycar": torch_ref.AnyCar({**TOKEN, "enc_layers": 0}, h, p),
}
outs = {}
for name, m in baselines.items():
    m.eval()
    with torch.no_grad():
        for t in m.parameters():
            t.add_(0.05 * torch.randn_like(t))
        outs[name] = m(io["history"], io["future_cmds"], io["z"]).contiguous()
    save_file({k: v.contiguous() for k, v in m.state_dict().items()}, os.path.join(out, f"{name}_state_dict.safetensors"))

# The text head with non-trivial BatchNorm statistics: a few training batches, then eval.
head = torch_ref.TextHead(12, 8)
with torch.no_grad():
    for _ in range(5):
        head(torch.randn(32, 12, generator=g) * 2 + 0.5)
    for t in head.parameters():
        t.add_(0.05 * torch.randn_like(t))
head.eval()
e = torch.randn(4, 12, generator=g)
with torch.no_grad():
    outs["text_head"] = head(e).contiguous()
save_file({k: v.contiguous() for k, v in head.state_dict().items()}, os.path.join(out, "text_head_state_dict.safetensors"))
save_file({**io, **{f"out.{k}": v for k, v in outs.items()}, "sentence_vectors": e},
          os.path.join(out, "io.safetensors"),
          metadata={"config": json.dumps(CONFIG), "token_config": json.dumps(TOKEN), "torch": torch.__version__})
print(f"baselines {list(baselines)} and the text head -> {out}")

// AdamW (Loshchilov & Hutter 2019, decoupled weight decay, PyTorch's update order) with
// global-norm gradient clipping folded in: the clip factor is computed on the device
// from the accumulated squared norm, so clipping needs no read-back.
//
// The kernels run over many parameter tensors per dispatch, one binding each, so their
// binding declarations and the per-tensor `switch` are generated for the adapter's
// binding limit by src/gpu/multi.rs, which appends them to this file. The math lives
// here; the generated entry points call it.

// P: OptimParams (src/gpu/params.rs). Length of tensor t of the dispatch:
fn tensor_len(t: u32) -> u32 { return P.lens[t / 4u][t % 4u]; }

// sumsq_multi: P = chunk, slot_base, chunks, lens. Workgroup (c, ·, t) sums x² over
// elements [c·chunk, (c+1)·chunk) of tensor t into SLOTS[slot_base + t·chunks + c]
// (0 past the tensor's end), so a long tensor is reduced by many workgroups.
fn sumsq_range(lid: u32, t: u32, c: u32) -> vec2<u32> {
    let start = c * P.chunk;
    return vec2<u32>(start + lid, min(start + P.chunk, tensor_len(t)));
}
fn sumsq_slot(t: u32, c: u32) -> u32 { return P.slot_base + t * P.chunks + c; }

// adamw_multi: P = lr, beta1, beta2, eps, weight_decay, bc1 = 1-beta1^t, bc2 = 1-beta2^t,
// max_norm, lens; SUMSQ = Σ g² over all parameters (1 element).
fn clip_factor(sumsq: f32) -> f32 {
    let max_norm = P.max_norm;
    if (max_norm > 0.0) { return min(1.0, max_norm / (sqrt(sumsq) + 1e-6)); }
    return 1.0;
}
// One element: returns the new (w, m, v).
fn adamw_update(w: f32, g: f32, m0: f32, v0: f32) -> vec3<f32> {
    let lr = P.lr; let b1 = P.beta1; let b2 = P.beta2;
    let m = b1 * m0 + (1.0 - b1) * g;
    let v = b2 * v0 + (1.0 - b2) * g * g;
    let step = (m / P.bc1) / (sqrt(v / P.bc2) + P.eps);
    return vec3<f32>(w * (1.0 - lr * P.weight_decay) - lr * step, m, v);
}

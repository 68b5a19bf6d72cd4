// AdamW (Loshchilov & Hutter 2019, decoupled weight decay, PyTorch's update order) with
// global-norm gradient clipping folded in: the clip factor is computed on the device
// from the accumulated squared norm, so clipping needs no read-back.
// P = [n, lr, beta1, beta2, eps, weight_decay, 1-beta1^t, 1-beta2^t, max_norm]
// I1 = grad, I2 = Σ g² over all parameters (1 element); O1 = param, O2 = m, O3 = v.
@group(0) @binding(1) var<storage, read> G: array<f32>;
@group(0) @binding(2) var<storage, read> SUMSQ: array<f32>;
@group(0) @binding(9) var<storage, read_write> W: array<f32>;
@group(0) @binding(10) var<storage, read_write> M: array<f32>;
@group(0) @binding(11) var<storage, read_write> Vv: array<f32>;

@compute @workgroup_size(256)
fn adamw(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
         @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * 256u + lid;
    if (i >= pu(0u)) { return; }
    let lr = pf(1u); let b1 = pf(2u); let b2 = pf(3u);
    let max_norm = pf(8u);
    var clip = 1.0;
    if (max_norm > 0.0) { clip = min(1.0, max_norm / (sqrt(SUMSQ[0]) + 1e-6)); }
    let g = G[i] * clip;
    let m = b1 * M[i] + (1.0 - b1) * g;
    let v = b2 * Vv[i] + (1.0 - b2) * g * g;
    M[i] = m;
    Vv[i] = v;
    let step = (m / pf(6u)) / (sqrt(v / pf(7u)) + pf(4u));
    W[i] = W[i] * (1.0 - lr * pf(5u)) - lr * step;
}

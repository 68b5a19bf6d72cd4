// LayerNorm over rows of `cols`, plain or as the post-LN residual sub-layer
// y = LayerNorm(x + dropout(a)) (Vaswani et al. 2017 §5.4; Crossformer's TSA), forward
// and backward in one pass each: the residual add and both dropout masks ride along,
// so a residual sub-layer costs one dispatch forward and two backward instead of five.
// The dropout mask of element i is dropout_scale(seed, i, p), as `Backend::dropout`.
//
// Forward (P: LayerNormParams rows, cols, eps, residual, dropout, seed); I1 = x, I2 = a, I3 = gamma,
// I4 = beta; O1 = y, O2 = the row statistics as (mean, rstd) pairs, O4 = s = x + dropout(a)
// (kept for the backward; a and s are 1-element placeholders when `residual` = 0).
// Backward (P: rows, cols, dropout, seed, param_group0 = row_groups, chunk_rows); I1 = s (the LayerNorm
// input), I2 = gamma, I3 = the (mean, rstd) pairs, I5 = dy; O1 = ds, O2 = dgamma, O3 = dbeta,
// O4 = da = dropout(ds) (written only when p > 0). One buffer of pairs rather than two
// keeps the backward at 8 storage buffers, WebGPU's default limit (I4 is not bound).
// The first `row_groups` workgroups compute ds; the ones after them dγ and dβ, a column
// per invocation (they read only inputs, so both jobs share one dispatch). With
// chunk_rows = 0 each column sums all rows (software Vulkan: one serial loop per column
// is cheap on a CPU core). On GPUs
// (chunk_rows > 0) a column's rows are split over workgroups of chunk_rows rows that
// write partial sums, O2 = [chunks, 2, cols], and layernorm_params_finish adds them.

// The LayerNorm input at element i. The residual form computes and stores it on the
// first read; later passes read it back from O4 (written by the same invocation).
fn ln_input_first(i: u32) -> f32 {
    if (P.residual == 0u) { return I1[i]; }
    var a = I2[i];
    if (P.dropout > 0.0) { a *= dropout_scale(P.seed, i, P.dropout); }
    let s = I1[i] + a;
    O4[i] = s;
    return s;
}
fn ln_input(i: u32) -> f32 {
    if (P.residual == 0u) { return I1[i]; }
    return O4[i];
}

// Backward: this invocation's share (columns start, start + step, …) of the row's
// Σ dy·γ and Σ dy·γ·x̂.
fn ln_dx_sums(base: u32, m: f32, r: f32, start: u32, step: u32) -> vec2<f32> {
    var a = 0.0;
    var b = 0.0;
    for (var j = start; j < P.cols; j += step) {
        let dxhat = I5[base + j] * I2[j];
        a += dxhat;
        b += dxhat * (I1[base + j] - m) * r;
    }
    return vec2<f32>(a, b);
}

// Backward, one element, given the row's a = mean(dy·γ) and b = mean(dy·γ·x̂).
fn ln_backward_store(i: u32, j: u32, m: f32, r: f32, a: f32, b: f32) {
    let xhat = (I1[i] - m) * r;
    let ds = r * (I5[i] * I2[j] - a - xhat * b);
    O1[i] = ds;
    if (P.dropout > 0.0) { O4[i] = ds * dropout_scale(P.seed, i, P.dropout); }
}

// layernorm_forward: one 256-wide workgroup per row (rows are d_model long, 64-512).
// Two passes (mean, then centred variance) for accuracy.
@compute @workgroup_size(256)
fn layernorm_forward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let row = linear_group(wid, nwg);
    if (row >= P.rows) { return; }
    let c = P.cols;
    let base = row * c;
    var s = 0.0;
    for (var j = lid; j < c; j += 256u) { s += ln_input_first(base + j); }
    let mean = wg_sum(lid, s) / f32(c);
    var v = 0.0;
    for (var j = lid; j < c; j += 256u) { let d = ln_input(base + j) - mean; v += d * d; }
    let rstd = inverseSqrt(wg_sum(lid, v) / f32(c) + P.eps);
    for (var j = lid; j < c; j += 256u) {
        O1[base + j] = (ln_input(base + j) - mean) * rstd * I3[j] + I4[j];
    }
    if (lid == 0u) { O2[2u * row] = mean; O2[2u * row + 1u] = rstd; }
}

// layernorm_backward_dx: one workgroup per row, then the parameter workgroups.
@compute @workgroup_size(256)
fn layernorm_backward_dx(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                         @builtin(local_invocation_index) lid: u32) {
    let row = linear_group(wid, nwg);
    if (row >= P.param_group0) { ln_param_group(row - P.param_group0, lid, 256u); return; }
    if (row >= P.rows) { return; }
    let c = P.cols;
    let base = row * c;
    let m = I3[2u * row];
    let r = I3[2u * row + 1u];
    let ab = ln_dx_sums(base, m, r, lid, 256u);
    let a = wg_sum(lid, ab.x) / f32(c);
    let b = wg_sum(lid, ab.y) / f32(c);
    for (var j = lid; j < c; j += 256u) { ln_backward_store(base + j, j, m, r, a, b); }
}

// *_lanes variants (software Vulkan): one invocation per row, no workgroup memory or
// barriers; rows are d_model long, so a serial loop over a row is cheap on a CPU core.
@compute @workgroup_size(64)
fn layernorm_forward_lanes(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                           @builtin(local_invocation_index) lid: u32) {
    let row = linear_group(wid, nwg) * 64u + lid;
    if (row >= P.rows) { return; }
    let c = P.cols;
    let base = row * c;
    var s = 0.0;
    for (var j = 0u; j < c; j++) { s += ln_input_first(base + j); }
    let mean = s / f32(c);
    var v = 0.0;
    for (var j = 0u; j < c; j++) { let d = ln_input(base + j) - mean; v += d * d; }
    let rstd = inverseSqrt(v / f32(c) + P.eps);
    for (var j = 0u; j < c; j++) { O1[base + j] = (ln_input(base + j) - mean) * rstd * I3[j] + I4[j]; }
    O2[2u * row] = mean;
    O2[2u * row + 1u] = rstd;
}

@compute @workgroup_size(64)
fn layernorm_backward_dx_lanes(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                               @builtin(local_invocation_index) lid: u32) {
    let g = linear_group(wid, nwg);
    if (g >= P.param_group0) { ln_param_group(g - P.param_group0, lid, 64u); return; }
    let row = g * 64u + lid;
    if (row >= P.rows) { return; }
    let c = P.cols;
    let base = row * c;
    let m = I3[2u * row];
    let r = I3[2u * row + 1u];
    let ab = ln_dx_sums(base, m, r, 0u, 1u) / f32(c);
    let a = ab.x;
    let b = ab.y;
    for (var j = 0u; j < c; j++) { ln_backward_store(base + j, j, m, r, a, b); }
}

// The parameter gradients of column j (if in range) over rows [r0, r1): Σ dy·x̂, Σ dy.
fn ln_param_sums(j: u32, r0: u32, r1: u32) -> vec2<f32> {
    let c = P.cols;
    var dg = 0.0;
    var db = 0.0;
    for (var r = r0; r < r1; r++) {
        let dy = I5[r * c + j];
        dg += dy * (I1[r * c + j] - I3[2u * r]) * I3[2u * r + 1u];
        db += dy;
    }
    return vec2<f32>(dg, db);
}

// Parameter workgroup `g` (counted after the row workgroups), `width` columns each.
fn ln_param_group(g: u32, lid: u32, width: u32) {
    let rows = P.rows;
    let c = P.cols;
    let chunk = P.chunk_rows;
    if (chunk == 0u) {
        let j = g * width + lid;
        if (j >= c) { return; }
        let s = ln_param_sums(j, 0u, rows);
        O2[j] = s.x;
        O3[j] = s.y;
        return;
    }
    let col_groups = (c + width - 1u) / width;
    let j = (g % col_groups) * width + lid;
    let k = g / col_groups;
    if (j >= c || k * chunk >= rows) { return; }
    let s = ln_param_sums(j, k * chunk, min(k * chunk + chunk, rows));
    O2[(2u * k) * c + j] = s.x;
    O2[(2u * k + 1u) * c + j] = s.y;
}

// layernorm_params_finish (P: chunks, cols); I1 = partials [chunks, 2, cols];
// O1 = dgamma, O2 = dbeta, summed over the chunks in order (deterministic).
@compute @workgroup_size(256)
fn layernorm_params_finish(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                           @builtin(local_invocation_index) lid: u32) {
    let j = linear_group(wid, nwg) * 256u + lid;
    let c = P.cols;
    if (j >= c) { return; }
    var dg = 0.0;
    var db = 0.0;
    for (var k = 0u; k < P.chunks; k++) {
        dg += I1[(2u * k) * c + j];
        db += I1[(2u * k + 1u) * c + j];
    }
    O1[j] = dg;
    O2[j] = db;
}

// Softmax over the last axis and BatchNorm1d (per channel of [n, c]), forward and
// backward (LayerNorm: layernorm.wgsl). Row kernels use one 256-wide workgroup per row:
// rows here are d_model long (64-256), so a row fits one pass of the workgroup.

// softmax: P: rows, cols; I1 = x, O1 = y.
@compute @workgroup_size(256)
fn softmax(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let row = linear_group(wid, nwg);
    if (row >= P.rows) { return; }
    let c = P.cols;
    let base = row * c;
    var m = -3.4e38;
    for (var j = lid; j < c; j += 256u) { m = max(m, I1[base + j]); }
    m = wg_max(lid, m);
    var s = 0.0;
    for (var j = lid; j < c; j += 256u) { s += exp(I1[base + j] - m); }
    s = wg_sum(lid, s);
    for (var j = lid; j < c; j += 256u) { O1[base + j] = exp(I1[base + j] - m) / s; }
}

// softmax_backward: P: rows, cols; I1 = y, I2 = dy, O1 = dx = y (dy - Σ y dy).
@compute @workgroup_size(256)
fn softmax_backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32) {
    let row = linear_group(wid, nwg);
    if (row >= P.rows) { return; }
    let c = P.cols;
    let base = row * c;
    var d = 0.0;
    for (var j = lid; j < c; j += 256u) { d += I1[base + j] * I2[base + j]; }
    d = wg_sum(lid, d);
    for (var j = lid; j < c; j += 256u) { O1[base + j] = I1[base + j] * (I2[base + j] - d); }
}

// batchnorm_stats: P: rows = n, cols = c, eps, momentum; I1 = x; O1 = mean, O2 = rstd,
// O3 = running_mean, O4 = running_var (updated in place with the unbiased variance,
// as torch.nn.BatchNorm1d does). One invocation per channel.
@compute @workgroup_size(256)
fn batchnorm_stats(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let j = linear_group(wid, nwg) * 256u + lid;
    let n = P.rows;
    let c = P.cols;
    if (j >= c) { return; }
    var s = 0.0;
    for (var i = 0u; i < n; i++) { s += I1[i * c + j]; }
    let mean = s / f32(n);
    var v = 0.0;
    for (var i = 0u; i < n; i++) { let d = I1[i * c + j] - mean; v += d * d; }
    v = v / f32(n);
    O1[j] = mean;
    O2[j] = inverseSqrt(v + P.eps);
    let mom = P.momentum;
    let unbias = select(1.0, f32(n) / (f32(n) - 1.0), n > 1u);
    O3[j] = (1.0 - mom) * O3[j] + mom * mean;
    O4[j] = (1.0 - mom) * O4[j] + mom * v * unbias;
}

// batchnorm_apply: P: rows = n, cols = c, eps, eval; I1 = x, I2 = gamma, I3 = beta, I4 = mean (or
// running mean), I5 = rstd (or, in eval mode, the running variance); O1 = y.
@compute @workgroup_size(256)
fn batchnorm_apply(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * 256u + lid;
    let c = P.cols;
    if (i >= P.rows * c) { return; }
    let j = i % c;
    var rstd = I5[j];
    if (P.eval == 1u) { rstd = 1.0 / sqrt(I5[j] + P.eps); }
    O1[i] = (I1[i] - I4[j]) * rstd * I2[j] + I3[j];
}

// Backward kernels: I1 = x, I2 = gamma, I3 = mean, I4 = rstd, I5 = dy; O1 = dx,
// O2 = dgamma, O3 = dbeta.

// batchnorm_backward_params: P: rows = n, cols = c; per channel.
@compute @workgroup_size(256)
fn batchnorm_backward_params(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                             @builtin(local_invocation_index) lid: u32) {
    let j = linear_group(wid, nwg) * 256u + lid;
    let n = P.rows;
    let c = P.cols;
    if (j >= c) { return; }
    var dg = 0.0;
    var db = 0.0;
    for (var i = 0u; i < n; i++) {
        let dy = I5[i * c + j];
        dg += dy * (I1[i * c + j] - I3[j]) * I4[j];
        db += dy;
    }
    O2[j] = dg;
    O3[j] = db;
}

// batchnorm_backward_dx: P: rows = n, cols = c; reads dgamma/dbeta written by the kernel above.
@compute @workgroup_size(256)
fn batchnorm_backward_dx(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                         @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * 256u + lid;
    let n = P.rows;
    let c = P.cols;
    if (i >= n * c) { return; }
    let j = i % c;
    let xhat = (I1[i] - I3[j]) * I4[j];
    O1[i] = I4[j] * I2[j] * (I5[i] - O3[j] / f32(n) - xhat * O2[j] / f32(n));
}

// *_lanes variants (software Vulkan): one invocation per row, no workgroup memory or
// barriers; rows are d_model long, so a serial loop over a row is cheap on a CPU core.

// softmax_lanes: as softmax.
@compute @workgroup_size(64)
fn softmax_lanes(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let row = linear_group(wid, nwg) * 64u + lid;
    if (row >= P.rows) { return; }
    let c = P.cols;
    let base = row * c;
    var m = -3.4e38;
    for (var j = 0u; j < c; j++) { m = max(m, I1[base + j]); }
    var s = 0.0;
    for (var j = 0u; j < c; j++) { s += exp(I1[base + j] - m); }
    for (var j = 0u; j < c; j++) { O1[base + j] = exp(I1[base + j] - m) / s; }
}

// softmax_backward_lanes: as softmax_backward.
@compute @workgroup_size(64)
fn softmax_backward_lanes(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                          @builtin(local_invocation_index) lid: u32) {
    let row = linear_group(wid, nwg) * 64u + lid;
    if (row >= P.rows) { return; }
    let c = P.cols;
    let base = row * c;
    var d = 0.0;
    for (var j = 0u; j < c; j++) { d += I1[base + j] * I2[base + j]; }
    for (var j = 0u; j < c; j++) { O1[base + j] = I1[base + j] * (I2[base + j] - d); }
}

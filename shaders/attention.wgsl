// Fused multi-head scaled-dot-product attention, flash-attention style (Dao et al. 2022):
// the forward pass runs an online softmax and keeps only the per-row log-sum-exp; the
// backward pass recomputes probabilities from it and the dropout mask from the RNG, so
// no [lq, lk] matrix is stored. Q/K/V/O are [batch, len, heads*dh] (Linear layout).
// P: AttentionParams (batch, heads, lq, lk, causal, dropout, seed, scale, q_batch,
// q_groups, and the Q, O and K/V row layouts: inner, outer, inner and row strides):
// entry b reads query set b % q_batch; O, dO and LSE are per entry (see AttnSpec).
// One invocation per query row (forward, dQ) or key row (dK, dV); 64 per workgroup:
// rows are few (B·D·NH·L), and each invocation keeps dh-long rows in registers.
// DH, the head dim, is a constant the host prepends per pipeline (`attention_kernel` in
// gpu/kernels.rs): loops of constant length over DH-long arrays let the compiler keep
// them in registers, where a run-time length left llvmpipe indexing per-lane scratch.
// ZLIK's sequences are short (L ≤ 10 segments, D = 8 channels, c = 10 routers), so the
// K/V rows of one (batch, head) are a few hundred bytes that every invocation of the
// pair reads from cache; staging them in workgroup memory would buy nothing here.

fn visible(i: u32, j: u32) -> bool { return P.causal == 0u || j + P.lq <= i + P.lk; }
fn mask(b: u32, h: u32, i: u32, j: u32) -> f32 {
    let p = P.dropout;
    if (p <= 0.0) { return 1.0; }
    return dropout_scale(P.seed, ((b * P.heads + h) * P.lq + i) * P.lk + j, p);
}
// Start of head h of row i of entry b, by RowLayout `l`.
fn row_at(l: vec4<u32>, b: u32, i: u32, h: u32) -> u32 {
    return (b / l.x) * l.y + (b % l.x) * l.z + i * l.w + h * DH;
}
fn q_at(b: u32, i: u32, h: u32) -> u32 { return row_at(P.q_layout, b % P.q_batch, i, h); }
fn o_at(b: u32, i: u32, h: u32) -> u32 { return row_at(P.o_layout, b, i, h); }
fn k_at(b: u32, j: u32, h: u32) -> u32 { return row_at(P.kv_layout, b, j, h); }

// attention_forward: R1 = out, R2 = lse.
@compute @workgroup_size(64)
fn attention_forward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let row = linear_group(wid, nwg) * 64u + lid;
    let heads = P.heads; let lq = P.lq; let lk = P.lk;
    if (row >= P.batch * heads * lq) { return; }
    let i = row % lq; let h = (row / lq) % heads; let b = row / (lq * heads);
    let qa = q_at(b, i, h);
    let oa = o_at(b, i, h);
    let scale = P.scale;
    // The query row is read once; every storage read is a per-lane gather on lavapipe.
    var qrow: array<f32, DH>;
    for (var d = 0u; d < DH; d++) { qrow[d] = Q[qa + d]; }
    var acc: array<f32, DH>;
    var m = -3.4e38;
    var l = 0.0;
    let k0 = k_at(b, 0u, h);
    for (var j = 0u; j < lk; j++) {
        if (!visible(i, j)) { continue; }
        let ka = k0 + j * P.kv_layout.w;
        var s = 0.0;
        for (var d = 0u; d < DH; d++) { s += qrow[d] * K[ka + d]; }
        s *= scale;
        let m_new = max(m, s);
        let corr = exp(m - m_new);
        let e = exp(s - m_new);
        l = l * corr + e;
        let w = e * mask(b, h, i, j);
        for (var d = 0u; d < DH; d++) { acc[d] = acc[d] * corr + w * V[ka + d]; }
        m = m_new;
    }
    let inv = select(0.0, 1.0 / l, l > 0.0);
    for (var d = 0u; d < DH; d++) { R1[oa + d] = acc[d] * inv; }
    R2[row] = select(0.0, m + log(l), l > 0.0);
}

// attention_backward_d: R1[2r] = D_i = dO_i·O_i per (entry, head, query row) r, the term
// that replaces Σ_j P_ij dP_ij (dropout too), and R1[2r + 1] = the row's LSE copied
// beside it. A dispatch of its own, read by both halves of attention_backward instead of
// a dot product per (query, key) pair there; the pair keeps that pass at 8 storage
// buffers, WebGPU's default limit (Q, K, V, dO, the pairs; dQ, dK, dV).
@compute @workgroup_size(64)
fn attention_backward_d(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                        @builtin(local_invocation_index) lid: u32) {
    let row = linear_group(wid, nwg) * 64u + lid;
    let heads = P.heads; let lq = P.lq;
    if (row >= P.batch * heads * lq) { return; }
    let oa = o_at(row / (lq * heads), row % lq, (row / lq) % heads);
    var di = 0.0;
    for (var d = 0u; d < DH; d++) { di += DO[oa + d] * O[oa + d]; }
    R1[2u * row] = di;
    R1[2u * row + 1u] = LSE[row];
}

// attention_backward: one dispatch after attention_backward_d (DI: the (D, LSE) pairs). The first q_groups
// workgroups compute dQ (R1), an invocation per row of a query set (summing over the
// batch entries that share it); the rest dK (R2) and dV (R3), an invocation per key row.
@compute @workgroup_size(64)
fn attention_backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                      @builtin(local_invocation_index) lid: u32) {
    let g = linear_group(wid, nwg);
    if (g < P.q_groups) { backward_dq(g * 64u + lid); } else { backward_dkdv((g - P.q_groups) * 64u + lid); }
}

fn backward_dq(row: u32) {
    let heads = P.heads; let lq = P.lq; let lk = P.lk; let qb = P.q_batch;
    if (row >= qb * heads * lq) { return; }
    let i = row % lq; let h = (row / lq) % heads; let qset = row / (lq * heads);
    let qa = q_at(qset, i, h);
    let scale = P.scale;
    var qrow: array<f32, DH>;
    for (var d = 0u; d < DH; d++) { qrow[d] = Q[qa + d]; }
    var dorow: array<f32, DH>;
    var krow: array<f32, DH>;
    var acc: array<f32, DH>;
    for (var b = qset; b < P.batch; b += qb) {
        let oa = o_at(b, i, h);
        for (var d = 0u; d < DH; d++) { dorow[d] = DO[oa + d]; }
        let r = (b * heads + h) * lq + i;
        let di = DI[2u * r];
        let lse = DI[2u * r + 1u];
        let k0 = k_at(b, 0u, h);
        for (var j = 0u; j < lk; j++) {
            if (!visible(i, j)) { continue; }
            let ka = k0 + j * P.kv_layout.w;
            var s = 0.0;
            var dp = 0.0;
            for (var d = 0u; d < DH; d++) { krow[d] = K[ka + d]; s += qrow[d] * krow[d]; dp += dorow[d] * V[ka + d]; }
            let p = exp(s * scale - lse);
            let ds = p * (mask(b, h, i, j) * dp - di) * scale;
            for (var d = 0u; d < DH; d++) { acc[d] += ds * krow[d]; }
        }
    }
    for (var d = 0u; d < DH; d++) { R1[qa + d] = acc[d]; }
}

fn backward_dkdv(row: u32) {
    let heads = P.heads; let lq = P.lq; let lk = P.lk;
    if (row >= P.batch * heads * lk) { return; }
    let j = row % lk; let h = (row / lk) % heads; let b = row / (lk * heads);
    let ka = k_at(b, j, h);
    let scale = P.scale;
    // This key's K and V rows are read once; each query's Q and dO rows once per pair.
    var krow: array<f32, DH>;
    var vrow: array<f32, DH>;
    for (var d = 0u; d < DH; d++) { krow[d] = K[ka + d]; vrow[d] = V[ka + d]; }
    var qrow: array<f32, DH>;
    var dorow: array<f32, DH>;
    var dk: array<f32, DH>;
    var dv: array<f32, DH>;
    let q0 = q_at(b, 0u, h);
    let o0 = o_at(b, 0u, h);
    let r0 = (b * heads + h) * lq;
    for (var i = 0u; i < lq; i++) {
        if (!visible(i, j)) { continue; }
        let qa = q0 + i * P.q_layout.w;
        let oa = o0 + i * P.o_layout.w;
        var s = 0.0; var dp = 0.0;
        for (var d = 0u; d < DH; d++) {
            qrow[d] = Q[qa + d];
            dorow[d] = DO[oa + d];
            s += qrow[d] * krow[d];
            dp += dorow[d] * vrow[d];
        }
        let p = exp(s * scale - DI[2u * (r0 + i) + 1u]);
        let mk = mask(b, h, i, j);
        let ds = p * (mk * dp - DI[2u * (r0 + i)]) * scale;
        for (var d = 0u; d < DH; d++) {
            dk[d] += ds * qrow[d];
            dv[d] += p * mk * dorow[d];
        }
    }
    for (var d = 0u; d < DH; d++) { R2[ka + d] = dk[d]; R3[ka + d] = dv[d]; }
}

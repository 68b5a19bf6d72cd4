// Shared by the matmul designs (matmul.wgsl, matmul_subgroup.wgsl), prepended to each.
// Batched C[b] = act(op(A[b]) · op(B[b]) + bias), either operand transposed, and
// optionally the row sums of op(A) (a Linear's bias gradient Σ_rows dY, computed beside
// its weight gradient dYᵀ·X by one extra column of workgroups instead of a dispatch).
// P: MatmulParams (src/gpu/params.rs): m, n, k, trans_a, trans_b, a/b_batch_stride,
// has_bias, act (0 = none, else unary code + 1), act_a, act_b, rowsum, keep_pre, aux.
// I1 = A, I2 = B, I3 = bias (1-element placeholder when absent), I6 = a tensor shaped
// like C, used as `aux` says: 1 = added to C (a gradient accumulated in place),
// 2 = C is multiplied by act'(I6) (an activation's backward, I6 its input); O1 = C (the
// activation's input when `keep_pre`, for its backward; else its output),
// O2 = row sums of op(A), [batch, m], O3 = act(C) when `keep_pre` (placeholders
// when unused).

// Store element `i` (column `col`) of the product: bias, then the activation.
fn store_c(i: u32, v: f32, col: u32) {
    var y = v;
    if (P.has_bias == 1u) { y += BIAS[col]; }
    if (P.aux == 1u) { y += ACC[i]; }
    if (P.aux == 2u) { C[i] = y * unary_grad(P.act - 1u, ACC[i], P.act_a); return; }
    if (P.act == 0u) { C[i] = y; return; }
    let post = unary_op(P.act - 1u, y, P.act_a, P.act_b);
    if (P.keep_pre == 1u) { C[i] = y; POST[i] = post; } else { C[i] = post; }
}

// True for the extra workgroup column when row sums are requested: it sums rows
// [row0, row0 + rows) of op(A) for batch `z`, `threads` invocations striding the rows.
fn rowsum_tile(wid: vec3<u32>, nwg: vec3<u32>, lid: u32, rows: u32, threads: u32) -> bool {
    if (P.rowsum == 0u || wid.x != nwg.x - 1u) { return false; }
    let m = P.m;
    let k = P.k;
    let a_base = wid.z * P.a_batch_stride;
    let ta = P.trans_a == 1u;
    for (var r = wid.y * rows + lid; r < min(wid.y * rows + rows, m); r += threads) {
        var acc = 0.0;
        for (var kk = 0u; kk < k; kk++) {
            acc += select(A[a_base + r * k + kk], A[a_base + kk * m + r], ta);
        }
        ROWSUM[wid.z * m + r] = acc;
    }
    return true;
}

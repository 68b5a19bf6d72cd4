// matmul_subgroup (lavapipe and other software Vulkan with subgroups of 8): llvmpipe
// runs a subgroup as the 8 SIMD lanes of one CPU thread, and every storage load is a
// per-lane gather. So the 8 lanes of a subgroup share 16 rows: each lane loads one row
// of an 8-row group and subgroupBroadcast (a register permute) hands it to all lanes,
// while each lane owns 2 columns. Per k step 4 gathers + 16 permutes feed 32 FMAs
// (matmul_lanes: 12 gathers). A 64-invocation workgroup covers 32 rows x 64 columns.
// Measured on a 2-core AVX-512 VM, quick-ZLIK shapes: 1.2-1.8x matmul_lanes.
// The epilogue in matmul_common.wgsl; bindings from src/gpu/params.rs (MatmulParams).
// WGSL requires the directive for subgroup built-ins; the module is assembled from
// several files, so `gpu::module_source` moves it to the top.
enable subgroups;

fn bc8(v: f32) -> array<f32, 8> {
    return array<f32, 8>(subgroupBroadcast(v, 0u), subgroupBroadcast(v, 1u), subgroupBroadcast(v, 2u),
        subgroupBroadcast(v, 3u), subgroupBroadcast(v, 4u), subgroupBroadcast(v, 5u),
        subgroupBroadcast(v, 6u), subgroupBroadcast(v, 7u));
}

@compute @workgroup_size(64)
fn matmul_subgroup(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32, @builtin(subgroup_invocation_id) lane: u32) {
    if (rowsum_tile(wid, nwg, lid, 32u, 64u)) { return; }
    let m = P.m;
    let n = P.n;
    let k = P.k;
    let ta = P.trans_a == 1u;
    let tb = P.trans_b == 1u;
    let a_base = wid.z * P.a_batch_stride;
    let b_base = wid.z * P.b_batch_stride;
    let row0 = wid.y * 32u + (lid / 32u) * 16u;
    let col = wid.x * 64u + lid % 32u;
    let a_rs = select(k, 1u, ta);
    let a_ks = select(1u, m, ta);
    let b_ks = select(n, 1u, tb);
    let b_cs = select(1u, k, tb);
    let bc0 = b_base + min(col, n - 1u) * b_cs;
    let bc1 = b_base + min(col + 32u, n - 1u) * b_cs;
    let last = m - 1u;
    let r0 = a_base + min(row0 + lane, last) * a_rs;
    let r1 = a_base + min(row0 + 8u + lane, last) * a_rs;
    var acc0 = vec4<f32>(0.0); var acc1 = vec4<f32>(0.0); var acc2 = vec4<f32>(0.0); var acc3 = vec4<f32>(0.0);
    var acc4 = vec4<f32>(0.0); var acc5 = vec4<f32>(0.0); var acc6 = vec4<f32>(0.0); var acc7 = vec4<f32>(0.0);
    for (var kk = 0u; kk < k; kk++) {
        let bk = kk * b_ks;
        let b0 = B[bc0 + bk];
        let b1 = B[bc1 + bk];
        let ak = kk * a_ks;
        let g0 = bc8(A[r0 + ak]);
        let g1 = bc8(A[r1 + ak]);
        let a0 = vec4<f32>(g0[0], g0[1], g0[2], g0[3]);
        let a1 = vec4<f32>(g0[4], g0[5], g0[6], g0[7]);
        let a2 = vec4<f32>(g1[0], g1[1], g1[2], g1[3]);
        let a3 = vec4<f32>(g1[4], g1[5], g1[6], g1[7]);
        acc0 += b0 * a0; acc1 += b0 * a1; acc2 += b0 * a2; acc3 += b0 * a3;
        acc4 += b1 * a0; acc5 += b1 * a1; acc6 += b1 * a2; acc7 += b1 * a3;
    }
    // Stores with constant register indices: a loop indexing `array<vec4>` by r / 4
    // would put the accumulators in per-lane scratch memory (a gather per element).
    let c_base = wid.z * m * n;
    store_rows4(c_base, row0, col, acc0); store_rows4(c_base, row0 + 4u, col, acc1);
    store_rows4(c_base, row0 + 8u, col, acc2); store_rows4(c_base, row0 + 12u, col, acc3);
    store_rows4(c_base, row0, col + 32u, acc4); store_rows4(c_base, row0 + 4u, col + 32u, acc5);
    store_rows4(c_base, row0 + 8u, col + 32u, acc6); store_rows4(c_base, row0 + 12u, col + 32u, acc7);
}

// Rows row0..row0+3 of column `col` from one accumulator.
fn store_rows4(c_base: u32, row0: u32, col: u32, v: vec4<f32>) {
    if (col >= P.n) { return; }
    if (row0 < P.m) { store_c(c_base + row0 * P.n + col, v.x, col); }
    if (row0 + 1u < P.m) { store_c(c_base + (row0 + 1u) * P.n + col, v.y, col); }
    if (row0 + 2u < P.m) { store_c(c_base + (row0 + 2u) * P.n + col, v.z, col); }
    if (row0 + 3u < P.m) { store_c(c_base + (row0 + 3u) * P.n + col, v.w, col); }
}

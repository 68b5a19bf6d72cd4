// The matmul designs for GPUs and for software Vulkan without subgroups; the epilogue
// in matmul_common.wgsl, parameters and bindings in src/gpu/params.rs (MatmulParams).
//
// matmul_tiled (GPUs): a 64x64 C tile per 256-invocation workgroup (16x16), each
// invocation a 4x4 register block. A and B tiles of depth 16 are staged in workgroup
// memory k-major, so the inner loop reads one vec4 of A and one vec4 of B per step
// (16 FMAs per 2 shared loads); the transposes are absorbed by the staging loads, which
// stay coalesced for every layout. Ragged edges are bounds-checked (zero-filled).

const TM: u32 = 64u;
const TN: u32 = 64u;
const TK: u32 = 16u;

var<workgroup> As: array<vec4<f32>, 256>; // [TK][TM/4]
var<workgroup> Bs: array<vec4<f32>, 256>; // [TK][TN/4]
var<workgroup> As1: array<f32, 1024>;
var<workgroup> Bs1: array<f32, 1024>;

fn a_at(a_base: u32, r: u32, kk: u32) -> f32 {
    let m = P.m;
    let k = P.k;
    if (r >= m || kk >= k) { return 0.0; }
    if (P.trans_a == 1u) { return A[a_base + kk * m + r]; }
    return A[a_base + r * k + kk];
}

// Stage the A tile [depth][tile] and B tile [depth][tile] of step k0 (1024 elements
// each, 4 per invocation of 256) k-major in workgroup memory, then repack them as vec4
// rows so the FMA loop issues vector loads. The index order is chosen per layout so
// consecutive invocations read consecutive addresses. Call from uniform control flow.
fn stage_tiles(t: u32, a_base: u32, b_base: u32, m0: u32, n0: u32, k0: u32, tile: u32, depth: u32) {
    for (var e = 0u; e < 4u; e++) {
        let idx = t + e * 256u;
        var r: u32; var kk: u32;
        if (P.trans_a == 1u) { kk = idx / tile; r = idx % tile; } else { r = idx / depth; kk = idx % depth; }
        As1[kk * tile + r] = a_at(a_base, m0 + r, k0 + kk);
        var c: u32; var kb: u32;
        if (P.trans_b == 1u) { c = idx / depth; kb = idx % depth; } else { kb = idx / tile; c = idx % tile; }
        Bs1[kb * tile + c] = b_at(b_base, k0 + kb, n0 + c);
    }
    workgroupBarrier();
    As[t] = vec4<f32>(As1[t * 4u], As1[t * 4u + 1u], As1[t * 4u + 2u], As1[t * 4u + 3u]);
    Bs[t] = vec4<f32>(Bs1[t * 4u], Bs1[t * 4u + 1u], Bs1[t * 4u + 2u], Bs1[t * 4u + 3u]);
    workgroupBarrier();
}

fn b_at(b_base: u32, kk: u32, c: u32) -> f32 {
    let n = P.n;
    let k = P.k;
    if (c >= n || kk >= k) { return 0.0; }
    if (P.trans_b == 1u) { return B[b_base + c * k + kk]; }
    return B[b_base + kk * n + c];
}

@compute @workgroup_size(256)
fn matmul_tiled(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) t: u32) {
    if (rowsum_tile(wid, nwg, t, TM, 256u)) { return; }
    let m = P.m;
    let n = P.n;
    let k = P.k;
    let batch = wid.z;
    let a_base = batch * P.a_batch_stride;
    let b_base = batch * P.b_batch_stride;
    let m0 = wid.y * TM;
    let n0 = wid.x * TN;
    let tx = t % 16u;
    let ty = t / 16u;
    var acc: array<vec4<f32>, 4>;
    for (var k0 = 0u; k0 < k; k0 += TK) {
        stage_tiles(t, a_base, b_base, m0, n0, k0, TM, TK);
        for (var kk = 0u; kk < TK; kk++) {
            let a = As[kk * 16u + ty];
            let b = Bs[kk * 16u + tx];
            acc[0] += a.x * b;
            acc[1] += a.y * b;
            acc[2] += a.z * b;
            acc[3] += a.w * b;
        }
        workgroupBarrier();
    }
    let c_base = batch * m * n;
    for (var i = 0u; i < 4u; i++) {
        let row = m0 + ty * 4u + i;
        if (row >= m) { break; }
        for (var j = 0u; j < 4u; j++) {
            let col = n0 + tx * 4u + j;
            if (col < n) { store_c(c_base + row * n + col, acc[i][j], col); }
        }
    }
}

// matmul_tiled_128 (GPUs with 256 invocations and 16 KiB of workgroup memory, for
// products of at least 128x128): a 128x128 C tile per workgroup, each invocation an 8x8
// register block, tiles of depth 8 — 64 FMAs per 4 shared vec4 loads, twice the reuse of
// matmul_tiled. Same staging scheme and workgroup arrays (reinterpreted).
const TM2: u32 = 128u;
const TK2: u32 = 8u;

@compute @workgroup_size(256)
fn matmul_tiled_128(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) t: u32) {
    if (rowsum_tile(wid, nwg, t, TM2, 256u)) { return; }
    let m = P.m;
    let n = P.n;
    let k = P.k;
    let a_base = wid.z * P.a_batch_stride;
    let b_base = wid.z * P.b_batch_stride;
    let m0 = wid.y * TM2;
    let n0 = wid.x * TM2;
    let tx = t % 16u;
    let ty = t / 16u;
    var acc: array<vec4<f32>, 16>; // row r: acc[2r] = columns 0-3, acc[2r + 1] = 4-7
    for (var k0 = 0u; k0 < k; k0 += TK2) {
        stage_tiles(t, a_base, b_base, m0, n0, k0, TM2, TK2);
        for (var kk = 0u; kk < TK2; kk++) {
            let a0 = As[kk * 32u + ty * 2u];
            let a1 = As[kk * 32u + ty * 2u + 1u];
            let b0 = Bs[kk * 32u + tx * 2u];
            let b1 = Bs[kk * 32u + tx * 2u + 1u];
            let a = array<f32, 8>(a0.x, a0.y, a0.z, a0.w, a1.x, a1.y, a1.z, a1.w);
            for (var r = 0u; r < 8u; r++) {
                acc[2u * r] += a[r] * b0;
                acc[2u * r + 1u] += a[r] * b1;
            }
        }
        workgroupBarrier();
    }
    let c_base = wid.z * m * n;
    for (var r = 0u; r < 8u; r++) {
        let row = m0 + ty * 8u + r;
        if (row >= m) { break; }
        for (var j = 0u; j < 8u; j++) {
            let col = n0 + tx * 8u + j;
            if (col < n) { store_c(c_base + row * n + col, acc[2u * r + j / 4u][j % 4u], col); }
        }
    }
}

// Write an 8-row x 4-column register block of C, skipping ragged edges.
fn store_8x4(c_base: u32, row0: u32, col0: u32, acc: array<vec4<f32>, 8>) {
    let m = P.m;
    let n = P.n;
    for (var j = 0u; j < 4u; j++) {
        let col = col0 + j;
        if (col >= n) { break; }
        for (var r = 0u; r < 8u; r++) {
            if (row0 + r < m) { store_c(c_base + (row0 + r) * n + col, acc[r][j], col); }
        }
    }
}

// matmul_lanes (lavapipe and other CPU-hosted Vulkan): no workgroup memory and no
// barriers (on llvmpipe a barrier switches every coroutine of the workgroup). Each
// invocation owns an 8x4 block of C in eight vec4 registers, so each k step costs 12
// loads for 32 FMAs; a 64-invocation workgroup (8x8) covers 64x32. Out-of-range
// rows/columns are clamped for loads and skipped for stores.
@compute @workgroup_size(64)
fn matmul_lanes(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    if (rowsum_tile(wid, nwg, lid, 64u, 64u)) { return; }
    let m = P.m;
    let n = P.n;
    let k = P.k;
    let ta = P.trans_a == 1u;
    let tb = P.trans_b == 1u;
    let a_base = wid.z * P.a_batch_stride;
    let b_base = wid.z * P.b_batch_stride;
    let row0 = wid.y * 64u + (lid / 8u) * 8u;
    let col0 = wid.x * 32u + (lid % 8u) * 4u;
    // Element strides of A along (row, k) and of B along (k, col) for either layout.
    let a_rs = select(k, 1u, ta);
    let a_ks = select(1u, m, ta);
    let b_ks = select(n, 1u, tb);
    let b_cs = select(1u, k, tb);
    let q = vec4<u32>(0u, 1u, 2u, 3u);
    let ra = a_base + min(vec4<u32>(row0) + q, vec4<u32>(m - 1u)) * a_rs;
    let rb = a_base + min(vec4<u32>(row0 + 4u) + q, vec4<u32>(m - 1u)) * a_rs;
    let cb = b_base + min(vec4<u32>(col0) + q, vec4<u32>(n - 1u)) * b_cs;
    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    var acc4 = vec4<f32>(0.0);
    var acc5 = vec4<f32>(0.0);
    var acc6 = vec4<f32>(0.0);
    var acc7 = vec4<f32>(0.0);
    for (var kk = 0u; kk < k; kk++) {
        let ak = kk * a_ks;
        let bk = kk * b_ks;
        let b = vec4<f32>(B[cb.x + bk], B[cb.y + bk], B[cb.z + bk], B[cb.w + bk]);
        acc0 += A[ra.x + ak] * b;
        acc1 += A[ra.y + ak] * b;
        acc2 += A[ra.z + ak] * b;
        acc3 += A[ra.w + ak] * b;
        acc4 += A[rb.x + ak] * b;
        acc5 += A[rb.y + ak] * b;
        acc6 += A[rb.z + ak] * b;
        acc7 += A[rb.w + ak] * b;
    }
    store_8x4(wid.z * m * n, row0, col0, array<vec4<f32>, 8>(acc0, acc1, acc2, acc3, acc4, acc5, acc6, acc7));
}

// matmul_lanes_vec4: matmul_lanes for the common aligned case (A not transposed, k and
// the B row length multiples of 4, batch strides too): A is read as vec4 along k and B
// as vec4 along k (B transposed, the Linear layout x·Wᵀ) or along columns, so one
// 16-byte load replaces four scalar ones. I4 = A and I5 = B bound again as vec4 arrays
// (A4, B4).

@compute @workgroup_size(64)
fn matmul_lanes_vec4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    if (rowsum_tile(wid, nwg, lid, 64u, 64u)) { return; }
    let m = P.m;
    let n = P.n;
    let k = P.k;
    let tb = P.trans_b == 1u;
    let a_base = wid.z * P.a_batch_stride;
    let b_base = wid.z * P.b_batch_stride;
    let row0 = wid.y * 64u + (lid / 8u) * 8u;
    let col0 = wid.x * 32u + (lid % 8u) * 4u;
    let q = vec4<u32>(0u, 1u, 2u, 3u);
    // vec4 indices of the start of each of the 8 A rows.
    let ra = (a_base + min(vec4<u32>(row0) + q, vec4<u32>(m - 1u)) * k) / 4u;
    let rb = (a_base + min(vec4<u32>(row0 + 4u) + q, vec4<u32>(m - 1u)) * k) / 4u;
    // B transposed: vec4 index of each column's start; else of the 4-column group
    // (n is a multiple of 4, so a group is either wholly inside or wholly outside).
    let cb = (b_base + min(vec4<u32>(col0) + q, vec4<u32>(n - 1u)) * k) / 4u;
    let cg = (b_base + min(col0, n - 4u)) / 4u;
    let n4 = n / 4u;
    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    var acc4 = vec4<f32>(0.0);
    var acc5 = vec4<f32>(0.0);
    var acc6 = vec4<f32>(0.0);
    var acc7 = vec4<f32>(0.0);
    for (var k4 = 0u; k4 < k / 4u; k4++) {
        let a0 = A4[ra.x + k4]; let a1 = A4[ra.y + k4]; let a2 = A4[ra.z + k4]; let a3 = A4[ra.w + k4];
        let a4 = A4[rb.x + k4]; let a5 = A4[rb.y + k4]; let a6 = A4[rb.z + k4]; let a7 = A4[rb.w + k4];
        var b0: vec4<f32>; var b1: vec4<f32>; var b2: vec4<f32>; var b3: vec4<f32>;
        if (tb) {
            // Columns along k: transpose the 4x4 block so b_j holds step j for 4 columns.
            let c0 = B4[cb.x + k4]; let c1 = B4[cb.y + k4]; let c2 = B4[cb.z + k4]; let c3 = B4[cb.w + k4];
            b0 = vec4<f32>(c0.x, c1.x, c2.x, c3.x);
            b1 = vec4<f32>(c0.y, c1.y, c2.y, c3.y);
            b2 = vec4<f32>(c0.z, c1.z, c2.z, c3.z);
            b3 = vec4<f32>(c0.w, c1.w, c2.w, c3.w);
        } else {
            let kb = k4 * 4u * n4 + cg;
            b0 = B4[kb]; b1 = B4[kb + n4]; b2 = B4[kb + 2u * n4]; b3 = B4[kb + 3u * n4];
        }
        acc0 += a0.x * b0 + a0.y * b1 + a0.z * b2 + a0.w * b3;
        acc1 += a1.x * b0 + a1.y * b1 + a1.z * b2 + a1.w * b3;
        acc2 += a2.x * b0 + a2.y * b1 + a2.z * b2 + a2.w * b3;
        acc3 += a3.x * b0 + a3.y * b1 + a3.z * b2 + a3.w * b3;
        acc4 += a4.x * b0 + a4.y * b1 + a4.z * b2 + a4.w * b3;
        acc5 += a5.x * b0 + a5.y * b1 + a5.z * b2 + a5.w * b3;
        acc6 += a6.x * b0 + a6.y * b1 + a6.z * b2 + a6.w * b3;
        acc7 += a7.x * b0 + a7.y * b1 + a7.z * b2 + a7.w * b3;
    }
    store_8x4(wid.z * m * n, row0, col0, array<vec4<f32>, 8>(acc0, acc1, acc2, acc3, acc4, acc5, acc6, acc7));
}


// Batched matmul C[b] = op(A[b]) · op(B[b]) (+ bias), either operand transposed.
// P = [m, n, k, trans_a, trans_b, a_batch_stride, b_batch_stride, has_bias]
// I1 = A, I2 = B, I3 = bias (a 1-element dummy when absent), O1 = C.
//
// matmul_tiled (GPUs): a 64x64 C tile per 256-invocation workgroup (16x16), each
// invocation a 4x4 register block. A and B tiles of depth 16 are staged in workgroup
// memory k-major, so the inner loop reads one vec4 of A and one vec4 of B per step
// (16 FMAs per 2 shared loads); the transposes are absorbed by the staging loads, which
// stay coalesced for every layout. Ragged edges are bounds-checked (zero-filled).
@group(0) @binding(1) var<storage, read> A: array<f32>;
@group(0) @binding(2) var<storage, read> B: array<f32>;
@group(0) @binding(3) var<storage, read> BIAS: array<f32>;
@group(0) @binding(9) var<storage, read_write> C: array<f32>;

const TM: u32 = 64u;
const TN: u32 = 64u;
const TK: u32 = 16u;

var<workgroup> As: array<vec4<f32>, 256>; // [TK][TM/4]
var<workgroup> Bs: array<vec4<f32>, 256>; // [TK][TN/4]
var<workgroup> As1: array<f32, 1024>;
var<workgroup> Bs1: array<f32, 1024>;

fn a_at(a_base: u32, r: u32, kk: u32) -> f32 {
    let m = pu(0u);
    let k = pu(2u);
    if (r >= m || kk >= k) { return 0.0; }
    if (pu(3u) == 1u) { return A[a_base + kk * m + r]; }
    return A[a_base + r * k + kk];
}

fn b_at(b_base: u32, kk: u32, c: u32) -> f32 {
    let n = pu(1u);
    let k = pu(2u);
    if (c >= n || kk >= k) { return 0.0; }
    if (pu(4u) == 1u) { return B[b_base + c * k + kk]; }
    return B[b_base + kk * n + c];
}

@compute @workgroup_size(256)
fn matmul_tiled(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) t: u32) {
    let m = pu(0u);
    let n = pu(1u);
    let k = pu(2u);
    let batch = wid.z;
    let a_base = batch * pu(5u);
    let b_base = batch * pu(6u);
    let m0 = wid.y * TM;
    let n0 = wid.x * TN;
    let tx = t % 16u;
    let ty = t / 16u;
    var acc: array<vec4<f32>, 4>;
    for (var k0 = 0u; k0 < k; k0 += TK) {
        // Staging: 1024 elements of each tile, 4 per invocation. The index order is
        // chosen per layout so consecutive invocations read consecutive addresses.
        for (var e = 0u; e < 4u; e++) {
            let idx = t + e * 256u;
            var r: u32; var kk: u32;
            if (pu(3u) == 1u) { kk = idx / TM; r = idx % TM; } else { r = idx / TK; kk = idx % TK; }
            As1[kk * TM + r] = a_at(a_base, m0 + r, k0 + kk);
            var c: u32; var kb: u32;
            if (pu(4u) == 1u) { c = idx / TK; kb = idx % TK; } else { kb = idx / TN; c = idx % TN; }
            Bs1[kb * TN + c] = b_at(b_base, k0 + kb, n0 + c);
        }
        workgroupBarrier();
        // Repack scalars as vec4 rows so the FMA loop issues vector loads.
        As[t] = vec4<f32>(As1[t * 4u], As1[t * 4u + 1u], As1[t * 4u + 2u], As1[t * 4u + 3u]);
        Bs[t] = vec4<f32>(Bs1[t * 4u], Bs1[t * 4u + 1u], Bs1[t * 4u + 2u], Bs1[t * 4u + 3u]);
        workgroupBarrier();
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
            if (col < n) {
                var v = acc[i][j];
                if (pu(7u) == 1u) { v += BIAS[col]; }
                C[c_base + row * n + col] = v;
            }
        }
    }
}

// matmul_lanes (lavapipe and other CPU-hosted Vulkan): no workgroup memory and no
// barriers (on llvmpipe a barrier switches every coroutine of the workgroup). Each
// invocation owns an 8x4 block of C in eight vec4 registers, so each k step costs 12
// loads for 32 FMAs; a 64-invocation workgroup (8x8) covers 64x32. Out-of-range
// rows/columns are clamped for loads and skipped for stores.
@compute @workgroup_size(64)
fn matmul_lanes(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let m = pu(0u);
    let n = pu(1u);
    let k = pu(2u);
    let ta = pu(3u) == 1u;
    let tb = pu(4u) == 1u;
    let a_base = wid.z * pu(5u);
    let b_base = wid.z * pu(6u);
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
    let c_base = wid.z * m * n;
    let has_bias = pu(7u) == 1u;
    for (var j = 0u; j < 4u; j++) {
        let col = col0 + j;
        if (col >= n) { break; }
        var bias = 0.0;
        if (has_bias) { bias = BIAS[col]; }
        if (row0 < m) { C[c_base + row0 * n + col] = acc0[j] + bias; }
        if (row0 + 1u < m) { C[c_base + (row0 + 1u) * n + col] = acc1[j] + bias; }
        if (row0 + 2u < m) { C[c_base + (row0 + 2u) * n + col] = acc2[j] + bias; }
        if (row0 + 3u < m) { C[c_base + (row0 + 3u) * n + col] = acc3[j] + bias; }
        if (row0 + 4u < m) { C[c_base + (row0 + 4u) * n + col] = acc4[j] + bias; }
        if (row0 + 5u < m) { C[c_base + (row0 + 5u) * n + col] = acc5[j] + bias; }
        if (row0 + 6u < m) { C[c_base + (row0 + 6u) * n + col] = acc6[j] + bias; }
        if (row0 + 7u < m) { C[c_base + (row0 + 7u) * n + col] = acc7[j] + bias; }
    }
}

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

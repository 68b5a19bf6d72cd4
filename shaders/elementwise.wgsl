// Pointwise maps and their backward, broadcasting binary ops, strided gathers/scatters (every permute,
// slice, expand, repeat and concat), fill and dropout. 256 invocations per workgroup:
// a multiple of every subgroup size seen (8 on lavapipe, 32 NVIDIA, 64 AMD), one
// element each, so loads are coalesced on GPUs and vectorise across lanes on lavapipe.
// Bindings (A, B in; Y out) are declared from src/gpu/params.rs, as in every file.

const WG: u32 = 256u;


// P: ElementwiseParams (src/gpu/params.rs), fields as each entry says.
fn shape_at(d: u32) -> u32 { return P.shape[d / 4u][d % 4u]; }
fn stride_at(s: u32) -> u32 { return P.strides[s / 4u][s % 4u]; }

// unary: P = n, code, a, b.
@compute @workgroup_size(256)
fn unary(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
         @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * WG + lid;
    if (i >= P.n) { return; }
    Y[i] = unary_op(P.code, A[i], P.a, P.b);
}

// dropout: P = n, a = p, seed; the backward pass runs the same kernel on dy.
@compute @workgroup_size(256)
fn dropout(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * WG + lid;
    if (i >= P.n) { return; }
    Y[i] = A[i] * dropout_scale(P.seed, i, P.a);
}

// fill: P = n, a = value; no inputs.
@compute @workgroup_size(256)
fn fill(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * WG + lid;
    if (i >= P.n) { return; }
    Y[i] = P.a;
}

// Source index of element `linear` through a strided view of rank <= 6 whose offset is
// `off` and whose strides start at `strides` entry `st`; the shape is `P.shape`.
fn src_of(off: u32, st: u32, rank: u32, linear: u32) -> u32 {
    var i = linear;
    var src = off;
    for (var d = 0u; d < rank; d++) {
        let dim = rank - 1u - d;
        let e = shape_at(dim);
        src += (i % e) * stride_at(st + dim);
        i /= e;
    }
    return src;
}

// copy_view (gather): P = n, rank, a_off + shape + strides 0..6 = the view; Y[i] = A[view(i)].
@compute @workgroup_size(256)
fn copy_view(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * WG + lid;
    if (i >= P.n) { return; }
    Y[i] = A[src_of(P.a_off, 0u, P.rank, i)];
}

// copy_into (scatter): P as copy_view; Y[view(i)] = A[i].
@compute @workgroup_size(256)
fn copy_into(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * WG + lid;
    if (i >= P.n) { return; }
    Y[src_of(P.a_off, 0u, P.rank, i)] = A[i];
}

fn bin(code: u32, a: f32, b: f32) -> f32 {
    switch code {
        case 0u: { return a + b; }
        case 1u: { return a - b; }
        case 2u: { return a * b; }
        default: { return a / b; }
    }
}

// binary: P = n, code, rank, contiguous, a_off, b_off, the shared shape, A's strides
// (strides 0..6) and B's (6..12). Broadcast dims have stride 0.
@compute @workgroup_size(256)
fn binary(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * WG + lid;
    if (i >= P.n) { return; }
    if (P.contiguous == 1u) {
        Y[i] = bin(P.code, A[i], B[i]);
        return;
    }
    let r = P.rank;
    Y[i] = bin(P.code, A[src_of(P.a_off, 0u, r, i)], B[src_of(P.b_off, 6u, r, i)]);
}


// unary_backward: P = n, code, a; A = x, B = dy, Y = dy * f'(x).
@compute @workgroup_size(256)
fn unary_backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * WG + lid;
    if (i >= P.n) { return; }
    let g = unary_grad(P.code, A[i], P.a);
    Y[i] = B[i] * g;
}

// Pointwise maps and their backward, broadcasting binary ops, strided gathers/scatters (every permute,
// slice, expand, repeat and concat), fill and dropout. 256 invocations per workgroup:
// a multiple of every subgroup size seen (8 on lavapipe, 32 NVIDIA, 64 AMD), one
// element each, so loads are coalesced on GPUs and vectorise across lanes on lavapipe.
// Binding convention (all files): inputs at 1..8, outputs at 9..12.
@group(0) @binding(1) var<storage, read> A: array<f32>;
@group(0) @binding(2) var<storage, read> B: array<f32>;
@group(0) @binding(9) var<storage, read_write> Y: array<f32>;

const WG: u32 = 256u;


// unary: P = [n, code, a, b]
@compute @workgroup_size(256)
fn unary(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
         @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * WG + lid;
    if (i >= pu(0u)) { return; }
    Y[i] = unary_op(pu(1u), A[i], pf(2u), pf(3u));
}

// dropout: P = [n, p, seed]; the backward pass runs the same kernel on dy.
@compute @workgroup_size(256)
fn dropout(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * WG + lid;
    if (i >= pu(0u)) { return; }
    Y[i] = A[i] * dropout_scale(pu(2u), i, pf(1u));
}

// fill: P = [n, value]; no inputs.
@compute @workgroup_size(256)
fn fill(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * WG + lid;
    if (i >= pu(0u)) { return; }
    Y[i] = pf(1u);
}

// A strided view: rank r <= 6 at word `at`: [offset, shape[6], strides[6]].
fn view_index(at: u32, rank: u32, linear: u32) -> u32 {
    var i = linear;
    var src = pu(at);
    for (var d = 0u; d < rank; d++) {
        let dim = rank - 1u - d;
        let e = pu(at + 1u + dim);
        src += (i % e) * pu(at + 7u + dim);
        i /= e;
    }
    return src;
}

// copy_view (gather): P = [n, rank, view@2..15]; Y[i] = A[view(i)].
@compute @workgroup_size(256)
fn copy_view(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * WG + lid;
    if (i >= pu(0u)) { return; }
    Y[i] = A[view_index(2u, pu(1u), i)];
}

// copy_into (scatter): P = [n, rank, view@2..15]; Y[view(i)] = A[i].
@compute @workgroup_size(256)
fn copy_into(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * WG + lid;
    if (i >= pu(0u)) { return; }
    Y[view_index(2u, pu(1u), i)] = A[i];
}

fn bin(code: u32, a: f32, b: f32) -> f32 {
    switch code {
        case 0u: { return a + b; }
        case 1u: { return a - b; }
        case 2u: { return a * b; }
        default: { return a / b; }
    }
}

// Source index of output element `linear` through the view whose offset is word `off`
// and whose strides start at word `st`; the shared shape starts at word 5.
fn src_of(off: u32, st: u32, rank: u32, linear: u32) -> u32 {
    var i = linear;
    var src = pu(off);
    for (var d = 0u; d < rank; d++) {
        let dim = rank - 1u - d;
        let e = pu(5u + dim);
        src += (i % e) * pu(st + dim);
        i /= e;
    }
    return src;
}

// binary: P = [n, code, rank, a_off, b_off, shape[6]@5, a_strides[6]@11, b_strides[6]@17,
//              contiguous@23]. Broadcast dims have stride 0.
@compute @workgroup_size(256)
fn binary(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * WG + lid;
    if (i >= pu(0u)) { return; }
    if (pu(23u) == 1u) {
        Y[i] = bin(pu(1u), A[i], B[i]);
        return;
    }
    let r = pu(2u);
    Y[i] = bin(pu(1u), A[src_of(3u, 11u, r, i)], B[src_of(4u, 17u, r, i)]);
}


// unary_backward: P = [n, code, a]; A = x, B = dy, Y = dy * f'(x).
@compute @workgroup_size(256)
fn unary_backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let i = linear_group(wid, nwg) * WG + lid;
    if (i >= pu(0u)) { return; }
    let g = unary_grad(pu(1u), A[i], pf(2u));
    Y[i] = B[i] * g;
}

// Prepended to every kernel file, after its family's interface: binding 0 of every
// kernel is `P`, one slot of the per-step uniform arena, typed per kernel family, and
// the storage buffers follow, all declared by src/gpu/params.rs from the Rust side's
// one description (a shader file declares no bindings).

// Linear workgroup index of a launch folded into 2-D (more than 65,535 groups).
fn linear_group(wid: vec3<u32>, nwg: vec3<u32>) -> u32 { return wid.y * nwg.x + wid.x; }

// PCG hash; bit-identical to src/rng.rs (counter-based dropout, no stored mask).
fn pcg(v: u32) -> u32 {
    let state = v * 747796405u + 2891336453u;
    let word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}
fn uniform01(seed: u32, i: u32) -> f32 { return f32(pcg(i ^ pcg(seed)) >> 8u) * (1.0 / 16777216.0); }
fn dropout_scale(seed: u32, i: u32, p: f32) -> f32 {
    if (uniform01(seed, i) >= p) { return 1.0 / (1.0 - p); }
    return 0.0;
}

// erf by Abramowitz & Stegun 7.1.26 (|err| < 1.5e-7), as in src/cpu/pointwise.rs.
fn erf(x: f32) -> f32 {
    let a = abs(x);
    let t = 1.0 / (1.0 + 0.3275911 * a);
    let y = 1.0 - (((((1.0614054 * t - 1.4531521) * t) + 1.4214138) * t - 0.28449674) * t + 0.2548296) * t * exp(-a * a);
    return sign(x) * y;
}

// The pointwise maps of `UnaryOp`, by code (see `unary_code` on the host).
fn unary_op(code: u32, x: f32, a: f32, b: f32) -> f32 {
    switch code {
        case 0u: { return a * x + b; }
        case 1u: { return max(x, 0.0); }
        case 2u: { return 0.5 * x * (1.0 + erf(x * 0.70710678)); }
        case 3u: { return sqrt(x); }
        case 4u: { return exp(x); }
        default: { return x * x; }
    }
}

// d unary_op(code, x) / dx (`a` = the affine map's slope).
fn unary_grad(code: u32, x: f32, a: f32) -> f32 {
    switch code {
        case 0u: { return a; }
        case 1u: { return select(0.0, 1.0, x > 0.0); }
        case 2u: { return 0.5 * (1.0 + erf(x * 0.70710678)) + x * exp(-0.5 * x * x) * 0.3989423; }
        case 3u: { return 0.5 / sqrt(x); }
        case 4u: { return exp(x); }
        default: { return 2.0 * x; }
    }
}

// Workgroup tree reductions for 256-invocation kernels; call from uniform control flow.
var<workgroup> red: array<f32, 256>;
fn wg_sum(lid: u32, v: f32) -> f32 {
    red[lid] = v;
    workgroupBarrier();
    for (var s = 128u; s > 0u; s >>= 1u) {
        if (lid < s) { red[lid] += red[lid + s]; }
        workgroupBarrier();
    }
    let r = red[0];
    workgroupBarrier();
    return r;
}
fn wg_max(lid: u32, v: f32) -> f32 {
    red[lid] = v;
    workgroupBarrier();
    for (var s = 128u; s > 0u; s >>= 1u) {
        if (lid < s) { red[lid] = max(red[lid], red[lid + s]); }
        workgroupBarrier();
    }
    let r = red[0];
    workgroupBarrier();
    return r;
}

// Sums over one axis of [outer, n, inner]. Two shapes of work:
// rows (inner == 1): one 256-wide workgroup per output, a tree reduction in workgroup
// memory, so a long row is read by 256 lanes in parallel and coalesced;
// cols (inner > 1): one invocation per output, looping over n; neighbouring lanes read
// neighbouring addresses, which is coalesced without any workgroup memory.

// reduce_rows: P: outer, n
@compute @workgroup_size(256)
fn reduce_rows(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let row = linear_group(wid, nwg);
    if (row >= P.outer) { return; }
    let n = P.n;
    var acc = 0.0;
    for (var j = lid; j < n; j += 256u) { acc += X[row * n + j]; }
    let s = wg_sum(lid, acc);
    if (lid == 0u) { Y[row] = s; }
}

// reduce_cols: P: outer, n, inner
@compute @workgroup_size(256)
fn reduce_cols(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let idx = linear_group(wid, nwg) * 256u + lid;
    let n = P.n;
    let inner = P.inner;
    if (idx >= P.outer * inner) { return; }
    let base = (idx / inner) * n * inner + idx % inner;
    var acc = 0.0;
    for (var r = 0u; r < n; r++) { acc += X[base + r * inner]; }
    Y[idx] = acc;
}


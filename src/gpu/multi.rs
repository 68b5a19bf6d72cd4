//! Kernels over many tensors per dispatch: the optimizer touches every parameter each
//! step (377 tensors in the paper model), and one dispatch per tensor per kernel was
//! 40 % of a quick step's dispatches. WGSL cannot index bindings at run time, so the
//! binding declarations and a `switch` over the tensor index are generated here for a
//! group size that fits the adapter's storage-buffer limit (8 on the most limited
//! adapters, 48 on lavapipe); the math stays in `shaders/optim.wgsl`.
use super::params::{KernelParams, OptimParams};
use super::pipelines::declare;
use super::{Access, Kernel};
use std::fmt::Write;

const OPTIM: &str = include_str!("../../shaders/optim.wgsl");

/// `OptimParams::lens` holds 24 lengths.
pub(crate) const MAX_ADAMW_GROUP: usize = 16;
pub(crate) const MAX_SUMSQ_GROUP: usize = 24;

/// Tensors per `adamw_multi` dispatch: 4 bindings each plus the norm.
pub(crate) fn adamw_group(max_storage_buffers: u32) -> usize {
    ((max_storage_buffers as usize).saturating_sub(1) / 4).clamp(1, MAX_ADAMW_GROUP)
}

/// Tensors per `sumsq_multi` dispatch: 1 binding each plus the slots.
pub(crate) fn sumsq_group(max_storage_buffers: u32) -> usize {
    (max_storage_buffers as usize).saturating_sub(1).clamp(1, MAX_SUMSQ_GROUP)
}

/// Generated kernels live for the process; one per (entry, group size).
fn cached(entry: &'static str, g: usize, make: impl FnOnce() -> String, inputs: u32, outputs: u32) -> Kernel {
    let (file, src) =
        super::generated_source(format!("optim.wgsl+{entry}x{g}"), || format!("{OPTIM}\n{}", make()));
    Kernel {
        file,
        src,
        params: OptimParams::WGSL,
        reads: &[],
        writes: &[],
        entry,
        inputs,
        outputs,
        first_output: inputs + 1,
    }
}

fn binding(out: &mut String, b: usize, name: &str, rw: bool) {
    out.push_str(&declare(b as u32, name, "array<f32>", if rw { Access::ReadWrite } else { Access::Read }));
}

/// I1..=IG = tensors, O1 = slots (see `sumsq_multi` in optim.wgsl).
pub(crate) fn sumsq_multi(g: usize) -> Kernel {
    let make = || {
        let mut s = String::new();
        for t in 0..g {
            binding(&mut s, 1 + t, &format!("X{t}"), false);
        }
        binding(&mut s, 1 + g, "SLOTS", true);
        s.push_str(
            "@compute @workgroup_size(256)\n\
             fn sumsq_multi(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {\n\
             \x20   let t = wid.z;\n\
             \x20   let r = sumsq_range(lid, t, wid.x);\n\
             \x20   var acc = 0.0;\n\
             \x20   switch t {\n",
        );
        for t in 0..g {
            let _ = writeln!(
                s,
                "        case {t}u: {{ for (var j = r.x; j < r.y; j += 256u) {{ let v = X{t}[j]; acc += v * v; }} }}"
            );
        }
        s.push_str(
            "        default: {}\n    }\n\
             \x20   let total = wg_sum(lid, acc);\n\
             \x20   if (lid == 0u) { SLOTS[sumsq_slot(t, wid.x)] = total; }\n}\n",
        );
        s
    };
    cached("sumsq_multi", g, make, g as u32, 1)
}

/// I1..=IG = gradients, I(G+1) = Σ g²; outputs (param, m, v) per tensor.
pub(crate) fn adamw_multi(g: usize) -> Kernel {
    let make = || {
        let mut s = String::new();
        for t in 0..g {
            binding(&mut s, 1 + t, &format!("G{t}"), false);
        }
        binding(&mut s, 1 + g, "SUMSQ", false);
        for t in 0..g {
            for (j, name) in ["W", "M", "V"].iter().enumerate() {
                binding(&mut s, 2 + g + 3 * t + j, &format!("{name}{t}"), true);
            }
        }
        s.push_str(
            "@compute @workgroup_size(256)\n\
             fn adamw_multi(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,\n\
             \x20              @builtin(local_invocation_index) lid: u32) {\n\
             \x20   let t = wid.z;\n\
             \x20   let i = linear_group(wid, nwg) * 256u + lid;\n\
             \x20   if (i >= tensor_len(t)) { return; }\n\
             \x20   let clip = clip_factor(SUMSQ[0]);\n\
             \x20   switch t {\n",
        );
        for t in 0..g {
            let _ = writeln!(
                s,
                "        case {t}u: {{ let r = adamw_update(W{t}[i], G{t}[i] * clip, M{t}[i], V{t}[i]); \
                 W{t}[i] = r.x; M{t}[i] = r.y; V{t}[i] = r.z; }}"
            );
        }
        s.push_str("        default: {}\n    }\n}\n");
        s
    };
    cached("adamw_multi", g, make, (g + 1) as u32, (3 * g) as u32)
}

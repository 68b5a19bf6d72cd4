//! A kernel family's interface (one WGSL file): its `#[repr(C)]` parameter struct and
//! its storage bindings, declared once here, with the WGSL that declares them generated
//! from the same text, so a field or a binding cannot be renamed, moved or retyped on one
//! side only and a shader file holds only its code. The WGSL text (`struct …`, the
//! binding-0 uniform `P`, then the storage buffers) is prepended to the family's shader
//! source when its module is built (`super::pipelines::module_source`); kernels read
//! `P.rows`, `P.eps`, … Every field is 4 bytes; arrays are of `vec4<u32>` (uniform
//! arrays need a 16-byte stride), placed at 16-byte offsets.
//!
//! Bindings: `reads` are read-only storage buffers from binding 1, `writes` read-write
//! ones from binding 9 (`FIRST_OUTPUT`), in the order the launchers pass tensors; each
//! entry point binds the first `inputs` and `outputs` of them. A type after a name
//! replaces `array<f32>` (a vec4 view of the same buffer).

/// One storage binding of a kernel family: its WGSL name and type.
pub(crate) type Binding = (&'static str, &'static str);

/// The parameters a kernel family reads: plain old data that fits one uniform slot.
pub(crate) trait KernelParams: bytemuck::Pod {
    /// The WGSL declaration of the struct and of `P`.
    const WGSL: &'static str;
    /// The family's read-only and read-write storage bindings, in binding order (empty
    /// for the generated many-tensor kernels, which declare theirs: `multi.rs`).
    const READS: &'static [Binding];
    const WRITES: &'static [Binding];
    /// (field, byte offset) in declaration order, for the layout test.
    #[cfg(test)]
    const OFFSETS: &'static [(&'static str, usize)];
}

macro_rules! kernel_params {
    (@ty) => { "array<f32>" };
    (@ty $ty:literal) => { $ty };
    ($($(#[$doc:meta])* $name:ident
        reads [$($read:ident $(: $rty_w:literal)?),*] writes [$($write:ident),*]
        { $($(#[$fdoc:meta])* $field:ident : $rty:ty => $wty:literal,)* })*) => {$(
        $(#[$doc])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, bytemuck::Pod, bytemuck::Zeroable)]
        pub(crate) struct $name {
            $($(#[$fdoc])* pub $field: $rty,)*
        }
        impl KernelParams for $name {
            const WGSL: &'static str = concat!(
                "struct ", stringify!($name), " {\n",
                $("    ", stringify!($field), ": ", $wty, ",\n",)*
                "}\n@group(0) @binding(0) var<uniform> P: ", stringify!($name), ";\n"
            );
            const READS: &'static [Binding] = &[$((stringify!($read), kernel_params!(@ty $($rty_w)?)),)*];
            const WRITES: &'static [Binding] = &[$((stringify!($write), kernel_params!(@ty)),)*];
            #[cfg(test)]
            const OFFSETS: &'static [(&'static str, usize)] =
                &[$((stringify!($field), std::mem::offset_of!($name, $field)),)*];
        }
        const _: () = assert!(std::mem::size_of::<$name>() <= super::PARAM_BYTES as usize);
    )*};
}

kernel_params! {
    /// elementwise.wgsl: unary/unary_backward (n, code, a, b), dropout (n, a = p, seed),
    /// fill (n, a = value), copy_view/copy_into (n, rank, a_off and the first six
    /// `strides` = the view), binary (n, code, rank, contiguous, both offsets, the shared
    /// `shape`; A's strides are `strides` 0..6, B's 6..12).
    ElementwiseParams reads [A, B] writes [Y] {
        n: u32 => "u32",
        code: u32 => "u32",
        rank: u32 => "u32",
        contiguous: u32 => "u32",
        a: f32 => "f32",
        b: f32 => "f32",
        seed: u32 => "u32",
        a_off: u32 => "u32",
        b_off: u32 => "u32",
        pad0: u32 => "u32",
        pad1: u32 => "u32",
        pad2: u32 => "u32",
        shape: [[u32; 4]; 2] => "array<vec4<u32>, 2>",
        strides: [[u32; 4]; 3] => "array<vec4<u32>, 3>",
    }

    /// reduce.wgsl: sums over `n` of `[outer, n, inner]`.
    ReduceParams reads [X] writes [Y] {
        outer: u32 => "u32",
        n: u32 => "u32",
        inner: u32 => "u32",
        pad0: u32 => "u32",
    }

    /// norm.wgsl: softmax over rows of `cols`; BatchNorm1d over `[rows = n, cols = c]`
    /// (`eval` = 1: apply the running statistics).
    NormParams reads [I1, I2, I3, I4, I5] writes [O1, O2, O3, O4] {
        rows: u32 => "u32",
        cols: u32 => "u32",
        eps: f32 => "f32",
        momentum: f32 => "f32",
        eval: u32 => "u32",
        pad0: u32 => "u32",
        pad1: u32 => "u32",
        pad2: u32 => "u32",
    }

    /// layernorm.wgsl: LayerNorm over rows of `cols`, with the residual input (`residual`
    /// = 1) and its dropout (p, seed); the backward's dγ/dβ workgroups start at group
    /// `param_group0`, each over `chunk_rows` rows (0: all rows); the finishing pass adds
    /// `chunks` partial sums.
    LayerNormParams reads [I1, I2, I3, I4, I5] writes [O1, O2, O3, O4] {
        rows: u32 => "u32",
        cols: u32 => "u32",
        eps: f32 => "f32",
        residual: u32 => "u32",
        dropout: f32 => "f32",
        seed: u32 => "u32",
        param_group0: u32 => "u32",
        chunk_rows: u32 => "u32",
        chunks: u32 => "u32",
        pad0: u32 => "u32",
        pad1: u32 => "u32",
        pad2: u32 => "u32",
    }

    /// matmul_common.wgsl (every matmul design): `C = op(A)·op(B)` per batch entry, the
    /// epilogue flags (bias, activation code + 1 and its affine a, b, row sums of op(A),
    /// keep the activation's input, aux: 1 add, 2 multiply by act'(aux)).
    MatmulParams
        reads [A, B, BIAS, A4: "array<vec4<f32>>", B4: "array<vec4<f32>>", ACC] writes [C, ROWSUM, POST]
    {
        m: u32 => "u32",
        n: u32 => "u32",
        k: u32 => "u32",
        trans_a: u32 => "u32",
        trans_b: u32 => "u32",
        a_batch_stride: u32 => "u32",
        b_batch_stride: u32 => "u32",
        has_bias: u32 => "u32",
        act: u32 => "u32",
        act_a: f32 => "f32",
        act_b: f32 => "f32",
        rowsum: u32 => "u32",
        keep_pre: u32 => "u32",
        aux: u32 => "u32",
        pad0: u32 => "u32",
        pad1: u32 => "u32",
    }

    /// attention.wgsl: `AttnSpec` (entry b reads query set b % q_batch); the backward's
    /// key-row workgroups start at `q_groups`; each layout is (inner, outer stride, inner
    /// stride, row stride) of `RowLayout`.
    AttentionParams reads [Q, K, V, O, LSE, DO, DI] writes [R1, R2, R3] {
        batch: u32 => "u32",
        heads: u32 => "u32",
        lq: u32 => "u32",
        lk: u32 => "u32",
        causal: u32 => "u32",
        dropout: f32 => "f32",
        seed: u32 => "u32",
        scale: f32 => "f32",
        q_batch: u32 => "u32",
        q_groups: u32 => "u32",
        pad0: u32 => "u32",
        pad1: u32 => "u32",
        q_layout: [u32; 4] => "vec4<u32>",
        o_layout: [u32; 4] => "vec4<u32>",
        kv_layout: [u32; 4] => "vec4<u32>",
    }

    /// optim.wgsl (generated many-tensor kernels): AdamW's step constants; Σ g² in
    /// `chunk`-element slices, slot of tensor t's slice c at `slot_base + t·chunks + c`;
    /// `lens` = each tensor's length (up to 24).
    OptimParams reads [] writes [] {
        lr: f32 => "f32",
        beta1: f32 => "f32",
        beta2: f32 => "f32",
        eps: f32 => "f32",
        weight_decay: f32 => "f32",
        bc1: f32 => "f32",
        bc2: f32 => "f32",
        max_norm: f32 => "f32",
        chunk: u32 => "u32",
        slot_base: u32 => "u32",
        chunks: u32 => "u32",
        pad0: u32 => "u32",
        lens: [[u32; 4]; 6] => "array<vec4<u32>, 6>",
    }
}

/// `x` into four-lane words (the layout of a `array<vec4<u32>, N>` field), zero-padded.
pub(crate) fn lanes<const N: usize>(x: impl IntoIterator<Item = u32>) -> [[u32; 4]; N] {
    let mut out = [[0u32; 4]; N];
    for (i, v) in x.into_iter().take(4 * N).enumerate() {
        out[i / 4][i % 4] = v;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// WGSL lays every struct out as naga computes it (uniform rules); each Rust field
    /// must sit at the same byte offset and the sizes must agree, or a kernel reads one
    /// field where the host wrote another.
    fn same_layout<T: KernelParams>() {
        let module =
            wgpu::naga::front::wgsl::parse_str(T::WGSL).unwrap_or_else(|e| panic!("{}: {e}", T::WGSL));
        let (_, ty) = module
            .types
            .iter()
            .find(|(_, t)| matches!(t.inner, wgpu::naga::TypeInner::Struct { .. }))
            .expect("a struct");
        let wgpu::naga::TypeInner::Struct { members, span } = &ty.inner else { unreachable!() };
        let wgsl: Vec<(String, usize)> =
            members.iter().map(|m| (m.name.clone().unwrap_or_default(), m.offset as usize)).collect();
        let rust: Vec<(String, usize)> = T::OFFSETS.iter().map(|&(n, o)| (n.to_string(), o)).collect();
        assert_eq!(wgsl, rust, "{}: field offsets differ", ty.name.as_deref().unwrap_or("?"));
        assert_eq!(
            *span as usize,
            std::mem::size_of::<T>(),
            "{}: size differs",
            ty.name.as_deref().unwrap_or("?")
        );
    }

    #[test]
    fn every_parameter_struct_has_the_layout_of_its_wgsl_mirror() {
        same_layout::<ElementwiseParams>();
        same_layout::<ReduceParams>();
        same_layout::<NormParams>();
        same_layout::<LayerNormParams>();
        same_layout::<MatmulParams>();
        same_layout::<AttentionParams>();
        same_layout::<OptimParams>();
    }

    #[test]
    fn lanes_fill_four_wide_words_in_order() {
        assert_eq!(lanes::<2>([1, 2, 3, 4, 5]), [[1, 2, 3, 4], [5, 0, 0, 0]]);
        assert_eq!(lanes::<1>(0..9), [[0, 1, 2, 3]]);
    }
}

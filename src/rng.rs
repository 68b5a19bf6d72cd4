//! Counter-based random numbers: the dropout mask of element `i` is a pure function of
//! `(seed, i)`, so no mask tensor is stored and the backward pass recomputes it (mask
//! generation was 17-49 % of the PyTorch step we measured). `shaders/common.wgsl` holds the
//! bit-identical WGSL twin.

/// PCG hash (Jarzynski & Olano, "Hash Functions for GPU Rendering", JCGT 2020).
#[inline(always)]
pub fn pcg(v: u32) -> u32 {
    let state = v.wrapping_mul(747_796_405).wrapping_add(2_891_336_453);
    let word = ((state >> ((state >> 28) + 4)) ^ state).wrapping_mul(277_803_737);
    (word >> 22) ^ word
}

/// Uniform in [0, 1) with 24 bits, for element `i` of a draw seeded by `seed`.
#[inline(always)]
pub fn uniform(seed: u32, i: u32) -> f32 {
    (pcg(i ^ pcg(seed)) >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// Host-side generator for parameter init and seeds (SplitMix64).
#[derive(Clone, Debug)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / 16_777_216.0)
    }
    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f32 {
        let u1 = ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
        let u2 = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
    }
}

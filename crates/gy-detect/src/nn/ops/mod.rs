//! Kernels of the inference engine: convolution (folded BatchNorm, bias, SiLU fused) as banded
//! im2col + GEMM or directly for depthwise filters, CARAFE reassembly, max-pooling, nearest
//! up-sampling, and the vectorisable exp / SiLU they share.
//!
//! Written for this project because no Rust tensor library came near onnxruntime on these
//! layers (issue 5's table: depthwise at 0.3–14 GFLOP/s in candle and burn); the dense part
//! stays on `matrixmultiply`'s AVX-512 GEMM.

pub mod amx;
mod carafe;
mod conv;
mod depthwise;
mod gemm;
mod pool;

pub use carafe::carafe;
pub use conv::{Conv, ConvShape};
pub use pool::{maxpool_same, upsample_nearest};

/// The widest vector instructions the kernels may use: hand-written AVX-512 and AVX2 + FMA
/// kernels, or the portable code (compiled for AVX2 where the CPU has it, by [`fast_path`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Simd {
    Portable,
    Avx2,
    Avx512,
}

#[cfg(test)]
thread_local! {
    /// Tests cap the kernels' level to check the narrower ones on this machine too.
    static SIMD_CAP: std::cell::Cell<Simd> = const { std::cell::Cell::new(Simd::Avx512) };
}

/// What this CPU offers (detected at run time; in tests, capped for the calling thread).
#[inline]
pub(crate) fn simd() -> Simd {
    #[cfg(target_arch = "x86_64")]
    let found = if std::arch::is_x86_feature_detected!("avx512f") {
        Simd::Avx512
    } else if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        Simd::Avx2
    } else {
        Simd::Portable
    };
    #[cfg(not(target_arch = "x86_64"))]
    let found = Simd::Portable;
    #[cfg(test)]
    let found = found.min(SIMD_CAP.with(|c| c.get()));
    found
}

/// Whether the AVX-512 kernels may run: the CPU has AVX-512F (and, in tests, they are not
/// switched off for the calling thread).
#[inline]
pub(crate) fn avx512_allowed() -> bool {
    simd() == Simd::Avx512
}

/// Whether the hand-written AVX2 + FMA kernels may run (they are used only where AVX-512 is
/// not: on AMD Zen 1-3 and Intel client cores, say).
#[inline]
pub(crate) fn avx2_allowed() -> bool {
    simd() == Simd::Avx2
}

/// Run `f` with the kernels capped at `cap` on this thread (the rayon pool's threads are not
/// affected: use it with single-threaded work).
#[cfg(test)]
pub(crate) fn with_simd_cap<R>(cap: Simd, f: impl FnOnce() -> R) -> R {
    let before = SIMD_CAP.with(|c| c.replace(cap));
    let r = f();
    SIMD_CAP.with(|c| c.set(before));
    r
}

/// A kernel body for [`fast_path`]. `run` must be `#[inline(always)]` (and so must what it
/// calls): only code inlined into the target-feature copy in `fast_path` is compiled for the
/// wider registers. Closures and fn items do not work for this: their bodies stay in a
/// separate baseline (SSE) function (the `FnOnce` shim), which is how the depthwise filters
/// once ran on SSE unnoticed; an associated function of a type is called directly.
pub(crate) trait Kernel<A> {
    type Output;
    fn run(args: A) -> Self::Output;
}

/// Run `K::run(args)` compiled for AVX-512 (or AVX2 + FMA) when the CPU has it (detected at
/// run time), else as compiled for the baseline.
#[inline(always)]
pub(crate) fn fast_path<K: Kernel<A>, A>(args: A) -> K::Output {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f,avx2,fma")]
        unsafe fn widest<K: Kernel<A>, A>(args: A) -> K::Output {
            K::run(args)
        }
        #[target_feature(enable = "avx2,fma")]
        unsafe fn wide<K: Kernel<A>, A>(args: A) -> K::Output {
            K::run(args)
        }
        match simd() {
            // SAFETY: the CPU supports AVX-512F, which implies AVX2 + FMA.
            Simd::Avx512 => return unsafe { widest::<K, A>(args) },
            // SAFETY: the CPU supports AVX2 and FMA.
            Simd::Avx2 => return unsafe { wide::<K, A>(args) },
            Simd::Portable => {}
        }
    }
    K::run(args)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Act {
    None,
    Silu,
}

/// Cephes' `expf`: `e^x = 2^n e^r` with `n = round(x log2 e)`, `r = x - n ln 2` (ln 2 split in
/// two for precision), `e^r = 1 + r + r^2 P(r)`. Shared by [`fast_exp`] and the vector SiLUs.
pub(crate) mod exp_poly {
    /// Inputs are clamped to this range (`e^x` stays a normal float).
    pub const MIN: f32 = -87.0;
    pub const MAX: f32 = 88.0;
    /// `ln 2 = LN2_HI + LN2_LO`.
    pub const LN2_HI: f32 = 0.693_359_4;
    pub const LN2_LO: f32 = -2.121_944_4e-4;
    /// `P`'s coefficients, highest degree first (Horner's order).
    pub const P: [f32; 6] = [
        1.987_569_1e-4,
        1.398_199_9e-3,
        8.333_452e-3,
        4.166_579_6e-2,
        0.166_666_65,
        0.5,
    ];
}

/// `e^x` to ~2 ulp (Cephes' `expf` polynomial) in plain arithmetic, so loops over it
/// vectorise; libm's `expf` is a call per element and took 8% of a GY forward pass.
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    use exp_poly::{LN2_HI, LN2_LO, MAX, MIN, P};
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23: adding it rounds to the nearest integer
    let x = x.clamp(MIN, MAX);
    let shifted = x * LOG2E + MAGIC;
    // The rounded integer sits in the low mantissa bits of `shifted` (no float-to-int
    // conversion, which Rust saturates with scalar code).
    let n_int = shifted.to_bits() as i32 - 0x4B40_0000;
    let n = shifted - MAGIC;
    let r = x - n * LN2_HI - n * LN2_LO;
    let mut p = P[0];
    for c in &P[1..] {
        p = p * r + c;
    }
    let y = p * r * r + r + 1.0;
    y * f32::from_bits(((n_int + 127) as u32) << 23)
}

#[inline(always)]
pub fn silu(x: f32) -> f32 {
    x / (1.0 + fast_exp(-x))
}

#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + fast_exp(-x))
}

/// [`bias_act`] as a [`Kernel`].
pub(crate) struct BiasAct;

impl<'a> Kernel<(&'a mut [f32], f32, Act)> for BiasAct {
    type Output = ();
    #[inline(always)]
    fn run(args: (&'a mut [f32], f32, Act)) {
        bias_act(args)
    }
}

/// Add the bias and apply the activation to one channel's run of outputs, in place.
#[inline(always)]
pub(crate) fn bias_act((v, bias, act): (&mut [f32], f32, Act)) {
    match act {
        Act::Silu => v.iter_mut().for_each(|x| *x = silu(*x + bias)),
        Act::None => v.iter_mut().for_each(|x| *x += bias),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_is_accurate() {
        let mut worst = 0.0f64;
        let mut x = -80.0f32;
        while x < 80.0 {
            let (a, b) = (fast_exp(x) as f64, (x as f64).exp());
            worst = worst.max((a - b).abs() / b);
            x += 0.0137;
        }
        assert!(worst < 3e-7, "relative error {worst:e}");
        assert!(silu(-200.0).abs() < 1e-30 && (silu(200.0) - 200.0).abs() < 1e-3);
    }

    #[test]
    fn the_vectorised_copy_computes_what_the_plain_one_does() {
        let xs: Vec<f32> = (0..1000).map(|i| (i as f32 - 500.0) * 0.037).collect();
        let plain: Vec<f32> = xs.iter().map(|&x| silu(x + 0.25)).collect();
        let mut wide = xs.clone();
        fast_path::<BiasAct, _>((&mut wide, 0.25, Act::Silu));
        assert_eq!(plain, wide);
    }
}

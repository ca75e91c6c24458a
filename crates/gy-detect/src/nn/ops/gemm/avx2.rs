//! The product's AVX2 + FMA kernels, for CPUs without AVX-512 (AMD Zen 1-3, Intel client
//! cores). Same packing and panels as the AVX-512 product; the micro-kernel keeps a 6 x 16
//! block of outputs in 12 of the 16 registers (two vectors of pixels and a broadcast weight
//! in the others). The 64-column panel is swept in 16-column strips, each strip outermost
//! over the weight blocks, so that the weights stream past a strip of at most `KC` rows; the
//! bias seeds, and the activation finishes, each block in registers. (A strip's rows lie 256
//! bytes apart and fall into 16 of a 32 KiB L1's 64 sets, so a full 192-row strip does not
//! quite stay in L1; a strip-contiguous panel and a padded row stride were both measured on
//! GY, whose reductions are mostly short, and gained nothing, docs/BENCHMARKS.md.)
//!
//! Before these kernels the AVX2 path materialised the im2col matrix and handed it to
//! matrixmultiply, which packed it again: on a Zen 3 core packing, copying and zeroing took
//! 22% of a GY forward pass, and bias + SiLU another pass over every output.

use std::arch::x86_64::*;

use super::{Act, PackedWeights, Panel, Pixels, KC, MR, NR};

/// Pixels per strip of the panel: two 8-lane vectors.
const STRIP: usize = 16;

/// `c[m x n] = act(A . B + bias)`, as [`PackedWeights::product`], `panel` the thread's
/// [`Panel`] (its columns past a block's are zeroed by `fill`, so strips load whole vectors).
///
/// # Safety
/// The CPU must have AVX2 and FMA; the pointers are [`PackedWeights::product`]'s promise.
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn product(
    a: &PackedWeights,
    b: Pixels,
    n: usize,
    c: *mut f32,
    ldc: usize,
    bias: &[f32],
    act: Act,
    panel: &mut Panel,
) {
    let (m, k) = (a.m, a.k);
    let blocks = m.div_ceil(MR);
    let taps = b.taps(k);
    for n0 in (0..n).step_by(NR) {
        let cols = NR.min(n - n0);
        let runs = b.runs((n0, cols));
        for k0 in (0..k).step_by(KC) {
            let kc = KC.min(k - k0);
            let first = k0 == 0;
            let last = k0 + kc == k;
            // SAFETY: rows [k0, k0 + kc) and columns [n0, n0 + cols) of B are the caller's.
            // SAFETY (copy_run): this function runs with AVX2.
            unsafe {
                b.fill((&taps, &runs), (k0, kc), (n0, cols), &mut panel.0, NR, |d, s| {
                    copy_run(d, s)
                })
            };
            for j in (0..cols).step_by(STRIP) {
                let width = STRIP.min(cols - j);
                let edge = Edge::new(width);
                for block in 0..blocks {
                    let rows = MR.min(m - block * MR);
                    // SAFETY: block `block` of the packed weights from row k0 has kc x MR
                    // values; the strip is kc rows of STRIP values at stride NR from column j
                    // of the panel; the C block is `rows` rows of `width` from (block * MR,
                    // n0 + j): inside the caller's promise.
                    unsafe {
                        let args = Args {
                            kc,
                            a: a.packed.as_ptr().add((block * k + k0) * MR),
                            b: panel.0.as_ptr().add(j),
                            c: c.add(block * MR * ldc + n0 + j),
                            ldc,
                            edge,
                            seed: first.then(|| bias.as_ptr().add(block * MR)),
                            act: if last { act } else { Act::None },
                        };
                        // As many vectors as the columns need: a map 8 or fewer pixels wide
                        // (GY's deepest, at 320x256) would spend half its multiply-adds on
                        // lanes that are not stored.
                        if width > 8 {
                            kernel_rows::<2>(rows, args)
                        } else {
                            kernel_rows::<1>(rows, args)
                        }
                    }
                }
            }
        }
    }
}

/// The lanes of a strip that hold outputs: all 16, or a tail with per-lane masks for the
/// masked loads and stores.
#[derive(Clone, Copy)]
struct Edge {
    full: bool,
    masks: [__m256i; 2],
}

impl Edge {
    #[target_feature(enable = "avx2")]
    fn new(width: usize) -> Edge {
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let mask = |v: usize| _mm256_cmpgt_epi32(_mm256_set1_epi32(width.saturating_sub(8 * v) as i32), lanes);
        Edge {
            full: width == STRIP,
            masks: [mask(0), mask(1)],
        }
    }
}

/// The micro-kernel's operands: `kc`, packed weights, the strip (row stride `NR`), outputs
/// and their row stride, which lanes are outputs, the bias that seeds a first pass, and the
/// activation to finish a last pass with.
#[derive(Clone, Copy)]
struct Args {
    kc: usize,
    a: *const f32,
    b: *const f32,
    c: *mut f32,
    ldc: usize,
    edge: Edge,
    seed: Option<*const f32>,
    act: Act,
}

#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn kernel_rows<const V: usize>(rows: usize, args: Args) {
    // SAFETY: the caller's promise for `args`; `rows` <= MR.
    unsafe {
        match rows {
            6 => kernel::<6, V>(args),
            5 => kernel::<5, V>(args),
            4 => kernel::<4, V>(args),
            3 => kernel::<3, V>(args),
            2 => kernel::<2, V>(args),
            _ => kernel::<1, V>(args),
        }
    }
}

/// `R` rows x up to `8 V` columns (lanes outside the edge untouched): `C = seed + A . B` when
/// `seed` (the bias) is given, else `C += A . B`; then the activation.
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn kernel<const R: usize, const V: usize>(args: Args) {
    let Args {
        kc,
        a,
        b,
        c,
        ldc,
        edge,
        seed,
        act,
    } = args;
    // SAFETY (whole body): the pointers cover kc x MR weights, kc rows of the strip (whole
    // vectors: the panel's spare columns are zero) and R rows of outputs at their strides,
    // with the lanes outside the edge never touched (masked loads and stores do not fault on
    // them).
    unsafe {
        let mut acc = [[_mm256_setzero_ps(); V]; R];
        for (r, row) in acc.iter_mut().enumerate() {
            for (v, lane) in row.iter_mut().enumerate() {
                *lane = match seed {
                    Some(bias) => _mm256_set1_ps(*bias.add(r)),
                    None if edge.full => _mm256_loadu_ps(c.add(r * ldc + 8 * v)),
                    None => _mm256_maskload_ps(c.add(r * ldc + 8 * v), edge.masks[v]),
                };
            }
        }
        for kk in 0..kc {
            let brow = b.add(kk * NR);
            let bv: [__m256; V] = std::array::from_fn(|v| _mm256_load_ps(brow.add(8 * v)));
            for (r, row) in acc.iter_mut().enumerate() {
                let av = _mm256_broadcast_ss(&*a.add(kk * MR + r));
                for (lane, &bl) in row.iter_mut().zip(&bv) {
                    *lane = _mm256_fmadd_ps(av, bl, *lane);
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            for (v, &lane) in row.iter().enumerate() {
                let lane = if act == Act::Silu { silu8(lane) } else { lane };
                // Masked stores only at the edge: they are slow on AMD's cores.
                if edge.full {
                    _mm256_storeu_ps(c.add(r * ldc + 8 * v), lane);
                } else {
                    _mm256_maskstore_ps(c.add(r * ldc + 8 * v), edge.masks[v], lane);
                }
            }
        }
    }
}

/// `x / (1 + e^-x)` on 8 lanes: `ops::fast_exp`'s polynomial, the power of two built in the
/// exponent bits, the division as `vrcpps` and one Newton step (within a few ulp of it; a
/// division per output cost ~5% of a GY pass).
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(in crate::nn::ops) fn silu8(x: __m256) -> __m256 {
    use crate::nn::ops::exp_poly::{LN2_HI, LN2_LO, MAX, MIN, P};
    let t = _mm256_min_ps(
        _mm256_max_ps(_mm256_sub_ps(_mm256_setzero_ps(), x), _mm256_set1_ps(MIN)),
        _mm256_set1_ps(MAX),
    );
    let n = _mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(_mm256_mul_ps(
        t,
        _mm256_set1_ps(std::f32::consts::LOG2_E),
    ));
    let r = _mm256_fnmadd_ps(
        n,
        _mm256_set1_ps(LN2_LO),
        _mm256_fnmadd_ps(n, _mm256_set1_ps(LN2_HI), t),
    );
    let mut p = _mm256_set1_ps(P[0]);
    for &c in &P[1..] {
        p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(c));
    }
    let one = _mm256_set1_ps(1.0);
    // 2^n for n in [-126, 127]: n + 127 in the exponent field.
    let pow2 = _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_add_epi32(
        _mm256_cvtps_epi32(n),
        _mm256_set1_epi32(127),
    )));
    let e = _mm256_mul_ps(_mm256_fmadd_ps(_mm256_mul_ps(p, r), r, _mm256_add_ps(r, one)), pow2);
    let d = _mm256_add_ps(one, e);
    let q = _mm256_rcp_ps(d);
    let q = _mm256_mul_ps(q, _mm256_fnmadd_ps(d, q, _mm256_set1_ps(2.0)));
    _mm256_mul_ps(x, q)
}

/// `dst = src` (equal lengths, at most a panel row: `NR`) in 8-lane moves, the tail masked,
/// the moves written out rather than looped: LLVM turns a loop of vector loads and stores into
/// a call to memcpy, which for these short runs cost more than the copying (it was 4% of a GY
/// pass on a Zen 3 core).
///
/// # Safety
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
#[inline]
pub(in crate::nn::ops) unsafe fn copy_run(dst: &mut [f32], src: &[f32]) {
    assert_eq!(dst.len(), src.len());
    let n = dst.len();
    assert!(n <= NR, "a run of at most one panel row");
    let (d, s) = (dst.as_mut_ptr(), src.as_ptr());
    macro_rules! moves {
        ($($i:literal)*) => {$(
            if n >= $i + 8 {
                // SAFETY: values $i..$i + 8 of both (n >= $i + 8).
                unsafe { _mm256_storeu_ps(d.add($i), _mm256_loadu_ps(s.add($i))) };
            }
        )*};
    }
    moves!(0 8 16 24 32 40 48 56);
    let done = n / 8 * 8;
    if done < n {
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let mask = _mm256_cmpgt_epi32(_mm256_set1_epi32((n - done) as i32), lanes);
        // SAFETY: the mask covers the n - done < 8 values left in both.
        unsafe { _mm256_maskstore_ps(d.add(done), mask, _mm256_maskload_ps(s.add(done), mask)) };
    }
}

/// One row split into its even then its odd columns (`split_columns` for stride 2), 16 values
/// at a time: each half of a pair of vectors ordered evens-then-odds within its 128-bit lanes
/// by `vpermps`, then the lanes recombined (the element loop was 4% of a GY pass on Zen 3).
///
/// # Safety
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn split_pairs(src: &[f32], dst: &mut [f32]) {
    assert_eq!(src.len(), dst.len());
    let w = src.len();
    let evens = w.div_ceil(2);
    // Within a vector: its evens in the low lane, its odds in the high lane.
    let order = _mm256_setr_epi32(0, 2, 4, 6, 1, 3, 5, 7);
    let blocks = w / 16;
    for i in 0..blocks {
        // SAFETY: values 16 i .. 16 i + 16 of src; 8 each at dst[8 i..] (evens) and
        // dst[evens + 8 i..] (odds), all inside the row.
        unsafe {
            let a = _mm256_permutevar8x32_ps(_mm256_loadu_ps(src.as_ptr().add(16 * i)), order);
            let b = _mm256_permutevar8x32_ps(_mm256_loadu_ps(src.as_ptr().add(16 * i + 8)), order);
            _mm256_storeu_ps(dst.as_mut_ptr().add(8 * i), _mm256_permute2f128_ps::<0x20>(a, b));
            _mm256_storeu_ps(
                dst.as_mut_ptr().add(evens + 8 * i),
                _mm256_permute2f128_ps::<0x31>(a, b),
            );
        }
    }
    for j in 16 * blocks..w {
        dst[if j % 2 == 0 { j / 2 } else { evens + j / 2 }] = src[j];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_vector_silu_is_the_scalar_one_within_a_few_ulp() {
        if !(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")) {
            eprintln!("skipped: this CPU has no AVX2 + FMA");
            return;
        }
        let xs: Vec<f32> = (0..20_000)
            .map(|i| (i as f32 - 10_000.0) * 0.0123)
            .chain([-200.0, 200.0, 0.0, -61.0, 60.0])
            .collect();
        let mut worst = 0.0f32;
        for chunk in xs.chunks_exact(8) {
            let mut out = [0.0f32; 8];
            // SAFETY: the CPU has AVX2 and FMA (checked above); 8 values in and out.
            unsafe { _mm256_storeu_ps(out.as_mut_ptr(), silu8(_mm256_loadu_ps(chunk.as_ptr()))) };
            for (&x, &y) in chunk.iter().zip(&out) {
                let want = super::super::super::silu(x);
                // Relative, except where |silu| is below 1e-20 (x < -50): near x = -87 the
                // reciprocal of a huge 1 + e^-x flushes to zero, an error of ~1e-36.
                let err = (y - want).abs() / want.abs().max(1e-20);
                worst = worst.max(err);
            }
        }
        assert!(worst < 5e-7, "relative error {worst:e}");
        eprintln!("worst relative error {worst:e}");
    }
}

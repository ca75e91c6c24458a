//! The product's AVX-512 kernels: a 6 x 64 block of outputs in 24 registers.

use std::arch::x86_64::*;

use super::{bias_act, Act, PackedWeights, Panel, Pixels, KC, MR, NR};

#[target_feature(enable = "avx512f,avx2,fma")]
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
        let masks: [__mmask16; 4] = std::array::from_fn(|v| {
            let lanes = cols.saturating_sub(16 * v).min(16);
            ((1u32 << lanes) - 1) as __mmask16
        });
        let runs = b.runs((n0, cols));
        for k0 in (0..k).step_by(KC) {
            let kc = KC.min(k - k0);
            let last = k0 + kc == k;
            // SAFETY: rows [k0, k0 + kc) and columns [n0, n0 + cols) of B are the caller's.
            // SAFETY (copy_run): this function runs with AVX-512F.
            unsafe {
                b.fill((&taps, &runs), (k0, kc), (n0, cols), &mut panel.0, NR, |d, s| {
                    copy_run(d, s)
                })
            };
            for block in 0..blocks {
                let rows = MR.min(m - block * MR);
                // SAFETY: block `block` of the packed weights from row k0 has kc x MR values; the
                // B block is kc rows of `cols` from (k0, n0), the C block `rows` rows of `cols`
                // from (block * MR, n0): inside the caller's promise.
                unsafe {
                    let ap = a.packed.as_ptr().add((block * k + k0) * MR);
                    let bp = panel.0.as_ptr();
                    let cp = c.add(block * MR * ldc + n0);
                    let seed = if k0 == 0 {
                        Some(bias.as_ptr().add(block * MR))
                    } else {
                        None
                    };
                    // As many vectors as the columns need: a narrow map's last block would
                    // otherwise spend most of its multiply-adds on masked-off lanes.
                    let args = (kc, ap, bp, cp, ldc, masks, seed);
                    match cols.div_ceil(16) {
                        4 => kernel_rows::<4>(rows, args),
                        3 => kernel_rows::<3>(rows, args),
                        2 => kernel_rows::<2>(rows, args),
                        _ => kernel_rows::<1>(rows, args),
                    }
                    if last && act != Act::None {
                        for r in 0..rows {
                            bias_act((std::slice::from_raw_parts_mut(cp.add(r * ldc), cols), 0.0, act));
                        }
                    }
                }
            }
        }
    }
}

/// `x / (1 + e^-x)` on 16 lanes: `ops::fast_exp`'s polynomial with `vscalefps` for the
/// power of two, the division as `vrcp14ps` and one Newton step (within 2 ulp of the
/// division, at a fraction of its cost: the epilogue of a narrow layer on AMX tiles costs
/// more than its product otherwise).
#[target_feature(enable = "avx512f")]
#[inline]
pub(in crate::nn::ops) fn silu16(x: __m512) -> __m512 {
    use crate::nn::ops::exp_poly::{LN2_HI, LN2_LO, MAX, MIN, P};
    let t = _mm512_min_ps(
        _mm512_max_ps(_mm512_sub_ps(_mm512_setzero_ps(), x), _mm512_set1_ps(MIN)),
        _mm512_set1_ps(MAX),
    );
    let n = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(_mm512_mul_ps(
        t,
        _mm512_set1_ps(std::f32::consts::LOG2_E),
    ));
    let r = _mm512_fnmadd_ps(
        n,
        _mm512_set1_ps(LN2_LO),
        _mm512_fnmadd_ps(n, _mm512_set1_ps(LN2_HI), t),
    );
    let mut p = _mm512_set1_ps(P[0]);
    for &c in &P[1..] {
        p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(c));
    }
    let one = _mm512_set1_ps(1.0);
    let e = _mm512_scalef_ps(_mm512_fmadd_ps(_mm512_mul_ps(p, r), r, _mm512_add_ps(r, one)), n);
    let d = _mm512_add_ps(one, e);
    let q = _mm512_rcp14_ps(d);
    let q = _mm512_mul_ps(q, _mm512_fnmadd_ps(d, q, _mm512_set1_ps(2.0)));
    _mm512_mul_ps(x, q)
}

/// One row split into its even then its odd columns (`split_columns` for stride 2), 32
/// values at a time by two-source permutes: the element-by-element loop cost 7% of a
/// GY pass once the products ran on AMX.
///
/// # Safety
/// The CPU must have AVX-512F.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn split_pairs(src: &[f32], dst: &mut [f32]) {
    assert_eq!(src.len(), dst.len());
    let w = src.len();
    let evens = w.div_ceil(2);
    let even_idx = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    let odd_idx = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
    let blocks = w / 32;
    for i in 0..blocks {
        // SAFETY: values 32 i .. 32 i + 32 of src; 16 each at dst[16 i..] (evens) and
        // dst[evens + 16 i..] (odds), all inside the row.
        unsafe {
            let a = _mm512_loadu_ps(src.as_ptr().add(32 * i));
            let b = _mm512_loadu_ps(src.as_ptr().add(32 * i + 16));
            _mm512_storeu_ps(dst.as_mut_ptr().add(16 * i), _mm512_permutex2var_ps(a, even_idx, b));
            _mm512_storeu_ps(
                dst.as_mut_ptr().add(evens + 16 * i),
                _mm512_permutex2var_ps(a, odd_idx, b),
            );
        }
    }
    for j in 32 * blocks..w {
        dst[if j % 2 == 0 { j / 2 } else { evens + j / 2 }] = src[j];
    }
}

/// `dst = src` (equal lengths) in masked 16-lane moves.
///
/// # Safety
/// The CPU must have AVX-512F.
#[target_feature(enable = "avx512f")]
#[inline]
pub(in crate::nn::ops) unsafe fn copy_run(dst: &mut [f32], src: &[f32]) {
    assert_eq!(dst.len(), src.len());
    for (d, s) in dst.chunks_mut(16).zip(src.chunks(16)) {
        let mask = ((1u32 << d.len()) - 1) as __mmask16;
        // SAFETY: `d` and `s` hold d.len() <= 16 values, and the mask covers only those.
        unsafe { _mm512_mask_storeu_ps(d.as_mut_ptr(), mask, _mm512_maskz_loadu_ps(mask, s.as_ptr())) };
    }
}

/// The micro-kernel's operands: `kc`, packed weights, panel (row stride `NR`), outputs and
/// their row stride, the column masks, the bias that seeds a first pass.
type KernelArgs = (
    usize,
    *const f32,
    *const f32,
    *mut f32,
    usize,
    [__mmask16; 4],
    Option<*const f32>,
);

#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn kernel_rows<const V: usize>(rows: usize, args: KernelArgs) {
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

/// `R` rows x up to `16 V` columns (lanes beyond `masks` untouched): `C = seed + A . B`
/// when `seed` (the bias) is given, else `C += A . B`.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn kernel<const R: usize, const V: usize>((kc, a, b, c, ldc, masks, seed): KernelArgs) {
    let ldb = NR;
    // SAFETY (whole body): the pointers cover kc x MR weights, kc x 64 pixels and R x 64
    // outputs at their strides, with the lanes outside `masks` never touched (masked loads
    // and stores do not fault on them).
    unsafe {
        let mut acc = [[_mm512_setzero_ps(); V]; R];
        for (r, row) in acc.iter_mut().enumerate() {
            for (v, lane) in row.iter_mut().enumerate() {
                *lane = match seed {
                    Some(bias) => _mm512_set1_ps(*bias.add(r)),
                    None => _mm512_maskz_loadu_ps(masks[v], c.add(r * ldc + 16 * v)),
                };
            }
        }
        for kk in 0..kc {
            let brow = b.add(kk * ldb);
            let bv: [__m512; V] = std::array::from_fn(|v| _mm512_maskz_loadu_ps(masks[v], brow.add(16 * v)));
            for (r, row) in acc.iter_mut().enumerate() {
                let av = _mm512_set1_ps(*a.add(kk * MR + r));
                for (lane, &bl) in row.iter_mut().zip(&bv) {
                    *lane = _mm512_fmadd_ps(av, bl, *lane);
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            for (v, &lane) in row.iter().enumerate() {
                _mm512_mask_storeu_ps(c.add(r * ldc + 16 * v), masks[v], lane);
            }
        }
    }
}

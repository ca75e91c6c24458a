//! The convolutions' matrix product `C = A . B + bias`, then the activation, with the weights
//! `A` packed once at load time and the pixels `B` read where they lie.
//!
//! In the channels-first layout a 1x1 convolution's `B` is the input map itself (a channel per
//! row, pixels contiguous), so a kernel that runs along pixels needs no packing of `B` at all:
//! a general GEMM (matrixmultiply) copies all of `B` into panels for every layer, 13% of a GY
//! forward pass. The AVX-512 micro-kernel keeps a 6 x 64 block of outputs in 24 registers,
//! broadcasting six weights and loading four vectors of pixels per step; blocks of `KC` rows
//! of `B` keep its columns in L1 while every row block of `A` passes over them. The bias seeds
//! the accumulators and the activation runs on the block while it is still in L1.
//! For k x k convolutions `B` is the im2col matrix, which is never built: each panel is
//! gathered from the input map directly (a materialised im2col cost 12% of a GY pass).
//! Without AVX-512 the product falls back to matrixmultiply on a materialised `B`.

use super::conv::valid_columns;
use super::{bias_act, Act};
use crate::nn::tensor::Tensor;

/// Where the product's `B` (`k x n`) comes from.
#[derive(Debug, Clone, Copy)]
pub enum Pixels<'a> {
    /// `k` rows of `n` values, row `r` at `ptr + r * ld` (the caller vouches for the memory).
    Rows { ptr: *const f32, ld: usize },
    /// The im2col matrix of a `k x k` convolution (stride `s`, padding `p`) over the channels
    /// of `x` from `c0`: row `(c, ky, kx)`, column `(oy, ox) - first` of a `wo`-wide output
    /// map (`first` lets a band of output rows start at its own first pixel). With `split`,
    /// the rows of `x` are split into column phases ([`split_columns`]), which the fp32
    /// kernel needs for strides above 1; the bf16 one reads stride 2 from the plain map.
    Patches {
        x: &'a Tensor,
        c0: usize,
        first: usize,
        k: usize,
        s: usize,
        p: usize,
        wo: usize,
        split: bool,
    },
}

/// Where phase `phase` starts in a row of `w` pixels split into `s` column phases.
#[inline(always)]
fn phase_start(phase: usize, w: usize, s: usize) -> usize {
    (0..phase).map(|q| (w - q.min(w)).div_ceil(s)).sum()
}

/// Each row of `x` rearranged into `s` phases: columns 0, s, 2s, ... then 1, s + 1, ... With
/// it every tap of a stride-`s` convolution reads a contiguous run (stride 2 gathered element
/// by element cost 8% of a GY pass). The identity for `s == 1`.
pub fn split_columns(x: &Tensor, s: usize) -> std::borrow::Cow<'_, Tensor> {
    if s == 1 {
        return std::borrow::Cow::Borrowed(x);
    }
    let mut out = Tensor::zeros(x.c, x.h, x.w);
    for (src, dst) in x.data.chunks(x.w).zip(out.data.chunks_mut(x.w)) {
        #[cfg(target_arch = "x86_64")]
        if s == 2 && super::avx512_allowed() {
            // SAFETY: the CPU has AVX-512F.
            unsafe { avx512::split_pairs(src, dst) };
            continue;
        }
        let mut at = 0;
        for phase in 0..s {
            for v in src.iter().skip(phase).step_by(s) {
                dst[at] = *v;
                at += 1;
            }
        }
    }
    std::borrow::Cow::Owned(out)
}

/// Where row `r` (= input channel, ky, kx) of a k x k convolution's im2col matrix reads:
/// output pixel `(oy, ox)` with `lo <= ox < hi` reads the value at `plane + (oy s + dy) w +
/// ox step + col` of `x.data` when that row exists (the others are padding, zero). `step` is
/// 1 in a column-phase-split tensor (each tap's columns are a contiguous run) and the stride
/// in a plain one.
#[derive(Debug, Clone, Copy)]
pub(super) struct Tap {
    pub plane: usize,
    pub dy: isize,
    pub col: isize,
    pub step: usize,
    pub lo: usize,
    pub hi: usize,
}

impl Tap {
    /// Row `r` of the convolution `(k, s, p)` over the channels of `x` from `c0`, `wo` outputs
    /// a row; `split`: whether the rows of `x` are split into column phases.
    pub fn new(x: &Tensor, c0: usize, (k, s, p): (usize, usize, usize), wo: usize, r: usize, split: bool) -> Tap {
        let (c, ky, kx) = (r / (k * k), (r / k) % k, r % k);
        let off = kx as isize - p as isize;
        let (lo, hi) = valid_columns(off, s, x.w, wo);
        let (col, step) = if split {
            // Input column ox * s + off lies in phase off mod s at ox + off div s.
            let (phase, shift) = (off.rem_euclid(s as isize) as usize, off.div_euclid(s as isize));
            (phase_start(phase, x.w, s) as isize + shift, 1)
        } else {
            (off, s)
        };
        Tap {
            plane: (c0 + c) * x.h * x.w,
            dy: ky as isize - p as isize,
            col,
            step,
            lo,
            hi,
        }
    }
}

impl Pixels<'_> {
    /// The taps of every im2col row (`k` of them), for [`Pixels::fill`] and the bf16 gather;
    /// none for `Rows`. Made once per product: a tap costs several integer divisions, and
    /// rebuilding each row's for every 64-column panel showed as 10% of a GY pass in a profile
    /// on a CPU with slow division (Skylake).
    pub(super) fn taps(&self, k: usize) -> Vec<Tap> {
        match *self {
            Pixels::Rows { .. } => Vec::new(),
            Pixels::Patches {
                x,
                c0,
                k: kk,
                s,
                p,
                wo,
                split,
                ..
            } => (0..k).map(|r| Tap::new(x, c0, (kk, s, p), wo, r, split)).collect(),
        }
    }

    /// Write rows `[k0, k0 + kc)`, columns `[n0, n0 + cols)` of `B` to `dst` (row stride `ld`;
    /// columns `cols..ld` of each row are zeroed when `ld > cols`). `taps`: [`Pixels::taps`].
    ///
    /// # Safety
    /// For `Rows`, the rows and columns read must be valid memory.
    ///
    /// `copy` moves one run (equal lengths): the runs are short, and LLVM turns a plain copy
    /// loop into a call to memcpy, which cost more than the copying (9% of a GY pass).
    #[inline(always)]
    pub(super) unsafe fn fill(
        &self,
        taps: &[Tap],
        (k0, kc): (usize, usize),
        (n0, cols): (usize, usize),
        dst: &mut [f32],
        ld: usize,
        copy: impl Fn(&mut [f32], &[f32]),
    ) {
        match *self {
            Pixels::Rows { ptr, ld: ldb } => {
                for kk in 0..kc {
                    // SAFETY: the caller's promise for `Rows`.
                    let src = unsafe { std::slice::from_raw_parts(ptr.add((k0 + kk) * ldb + n0), cols) };
                    let row = &mut dst[kk * ld..kk * ld + ld.max(cols)];
                    copy(&mut row[..cols], src);
                    row[cols..].fill(0.0);
                }
            }
            Pixels::Patches {
                x, first, s, wo, split, ..
            } => {
                // Stride 1 reads the same with or without the split (its identity).
                assert!(split || s == 1, "the fp32 gather reads column-phase-split rows");
                // The block's columns, one run per output row it touches: (column in the
                // block, output row, first output column, length). The same for every row of B.
                let mut runs = Vec::with_capacity(cols / wo.max(1) + 2);
                let (mut oy, mut ox) = ((first + n0) / wo, (first + n0) % wo);
                let mut j = 0;
                while j < cols {
                    let run = (wo - ox).min(cols - j);
                    runs.push((j, oy, ox, run));
                    j += run;
                    (oy, ox) = (oy + 1, 0);
                }
                for kk in 0..kc {
                    let tap = &taps[k0 + kk];
                    let row = &mut dst[kk * ld..kk * ld + ld.max(cols)];
                    row.fill(0.0);
                    for &(j, oy, ox, run) in &runs {
                        let iy = (oy * s) as isize + tap.dy;
                        let (a, b) = (ox.max(tap.lo), (ox + run).min(tap.hi));
                        if iy >= 0 && (iy as usize) < x.h && a < b {
                            let start = tap.plane + iy as usize * x.w + (a as isize + tap.col) as usize;
                            let out = &mut row[j + a - ox..j + b - ox];
                            copy(out, &x.data[start..start + (b - a)]);
                        }
                    }
                }
            }
        }
    }
}

/// Rows of `A` (output channels) per micro-kernel block.
const MR: usize = 6;
/// Columns (pixels) per micro-kernel block: four 16-lane vectors.
const NR: usize = 64;
/// Rows of `B` per pass: 192 rows x 64 columns x 4 bytes = 48 KiB, one L1.
const KC: usize = 192;

/// `m x k` weights, row-major as given and packed for the micro-kernel: blocks of `MR` rows,
/// each stored `k x MR` (the last block padded with zeros).
#[derive(Debug, Clone)]
pub struct PackedWeights {
    pub m: usize,
    pub k: usize,
    rows: Vec<f32>,
    packed: Vec<f32>,
    /// The same weights as bf16 AMX tiles, when the network runs in bf16.
    amx: Option<super::amx::AmxWeights>,
}

impl PackedWeights {
    pub fn new(m: usize, k: usize, a: &[f32]) -> PackedWeights {
        assert_eq!(a.len(), m * k, "weights are m x k");
        let blocks = m.div_ceil(MR);
        let mut packed = vec![0.0f32; blocks * k * MR];
        for (row, weights) in a.chunks(k).enumerate() {
            let (block, r) = (row / MR, row % MR);
            for (kk, &v) in weights.iter().enumerate() {
                packed[(block * k + kk) * MR + r] = v;
            }
        }
        PackedWeights {
            m,
            k,
            rows: a.to_vec(),
            packed,
            amx: None,
        }
    }

    /// Run the product on AMX tiles in bf16 from now on (the caller checked
    /// [`super::amx::available`]).
    pub fn use_bf16(&mut self) {
        self.amx = Some(super::amx::AmxWeights::new(self.m, self.k, &self.rows));
    }

    /// Whether [`PackedWeights::product`] reads `Pixels::Patches` of stride 2 from the plain
    /// map (the bf16 kernel does; the fp32 one needs its rows split into column phases).
    pub fn reads_stride2_plain(&self) -> bool {
        self.amx.is_some()
    }

    /// `c[m x n] = act(A . B + bias)` for `n` columns of `b`, `c` with row stride `ldc`.
    ///
    /// # Safety
    /// `b`'s rows (for `Pixels::Rows`) must be valid for reads of `n` values, `c` for writes of
    /// `m` rows of `n` at stride `ldc`, and nothing else may access those elements of `c`.
    pub unsafe fn product(&self, b: Pixels, n: usize, c: *mut f32, ldc: usize, bias: &[f32], act: Act) {
        assert_eq!(bias.len(), self.m, "one bias per row");
        if let Some(amx) = &self.amx {
            // SAFETY: the caller's promise; `use_bf16` was called only where AMX is available.
            unsafe { amx.product(b, n, c, ldc, bias, act) };
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if super::avx512_allowed() {
            // SAFETY: the CPU has AVX-512F; the pointers are the caller's promise.
            unsafe { avx512::product(self, b, n, c, ldc, bias, act) };
            return;
        }
        let materialised;
        let (b, ldb) = match b {
            Pixels::Rows { ptr, ld } => (ptr, ld),
            patches => {
                let mut all = vec![0.0f32; self.k * n];
                let taps = patches.taps(self.k);
                // SAFETY: patches read only the tensor they borrow.
                unsafe { patches.fill(&taps, (0, self.k), (0, n), &mut all, n, |d, s| d.copy_from_slice(s)) };
                materialised = all;
                (materialised.as_ptr(), n)
            }
        };
        // SAFETY: the caller's promise, as above.
        unsafe {
            matrixmultiply::sgemm(
                self.m,
                self.k,
                n,
                1.0,
                self.rows.as_ptr(),
                self.k as isize,
                1,
                b,
                ldb as isize,
                1,
                0.0,
                c,
                ldc as isize,
                1,
            );
        }
        for (o, &bias) in bias.iter().enumerate() {
            // SAFETY: row o of c, n elements (the caller's promise).
            let row = unsafe { std::slice::from_raw_parts_mut(c.add(o * ldc), n) };
            super::fast_path::<super::BiasAct, _>((row, bias, act));
        }
    }
}

#[cfg(target_arch = "x86_64")]
pub(super) mod avx512 {
    use std::arch::x86_64::*;

    use super::{bias_act, Act, PackedWeights, Pixels, KC, MR, NR};

    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn product(
        a: &PackedWeights,
        b: Pixels,
        n: usize,
        c: *mut f32,
        ldc: usize,
        bias: &[f32],
        act: Act,
    ) {
        /// One `KC x NR` block of `B`, copied contiguous: rows of a map lie a plane apart, and
        /// at strides near a multiple of 4 KiB they would fall into a few L1 sets and evict
        /// each other (unpacked, the product ran at 77 GFLOP/s in GY instead of ~95).
        #[repr(align(64))]
        struct Panel([f32; KC * NR]);
        let mut panel = Panel([0.0; KC * NR]);
        let (m, k) = (a.m, a.k);
        let blocks = m.div_ceil(MR);
        let taps = b.taps(k);
        for n0 in (0..n).step_by(NR) {
            let cols = NR.min(n - n0);
            let masks: [__mmask16; 4] = std::array::from_fn(|v| {
                let lanes = cols.saturating_sub(16 * v).min(16);
                ((1u32 << lanes) - 1) as __mmask16
            });
            for k0 in (0..k).step_by(KC) {
                let kc = KC.min(k - k0);
                let last = k0 + kc == k;
                // SAFETY: rows [k0, k0 + kc) and columns [n0, n0 + cols) of B are the caller's.
                // SAFETY (copy_run): this function runs with AVX-512F.
                unsafe { b.fill(&taps, (k0, kc), (n0, cols), &mut panel.0, NR, |d, s| copy_run(d, s)) };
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
        let t = _mm512_min_ps(
            _mm512_max_ps(_mm512_sub_ps(_mm512_setzero_ps(), x), _mm512_set1_ps(-87.0)),
            _mm512_set1_ps(88.0),
        );
        let n = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(_mm512_mul_ps(
            t,
            _mm512_set1_ps(std::f32::consts::LOG2_E),
        ));
        let r = _mm512_fnmadd_ps(
            n,
            _mm512_set1_ps(-2.121_944_4e-4),
            _mm512_fnmadd_ps(n, _mm512_set1_ps(0.693_359_4), t),
        );
        let mut p = _mm512_set1_ps(1.987_569_1e-4);
        for c in [1.398_199_9e-3, 8.333_452e-3, 4.166_579_6e-2, 0.166_666_65, 0.5] {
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
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_product_equals_the_definition_across_blocks_and_tails() {
        // m not a multiple of MR, k over two KC passes, n with a partial last block.
        for &(m, k, n) in &[(13usize, 400usize, 83usize), (6, 192, 64), (1, 1, 1), (7, 5, 130)] {
            let a: Vec<f32> = (0..m * k).map(|i| ((i * 7919) % 23) as f32 * 0.05 - 0.5).collect();
            let b: Vec<f32> = (0..k * n).map(|i| ((i * 104729) % 31) as f32 * 0.03 - 0.4).collect();
            let bias: Vec<f32> = (0..m).map(|i| i as f32 * 0.1).collect();
            let mut c = vec![f32::NAN; m * n];
            let packed = PackedWeights::new(m, k, &a);
            // SAFETY: b is k x n, c is m x n.
            unsafe {
                packed.product(
                    Pixels::Rows { ptr: b.as_ptr(), ld: n },
                    n,
                    c.as_mut_ptr(),
                    n,
                    &bias,
                    Act::None,
                )
            };
            for i in 0..m {
                for j in 0..n {
                    let want: f64 =
                        bias[i] as f64 + (0..k).map(|t| a[i * k + t] as f64 * b[t * n + j] as f64).sum::<f64>();
                    let got = c[i * n + j] as f64;
                    assert!(
                        (got - want).abs() < 1e-4 * (1.0 + want.abs()),
                        "{m}x{k}x{n} at ({i}, {j}): {got} vs {want}"
                    );
                }
            }
        }
    }

    /// The vector split of stride 2 and the element loop give the same phases, for widths
    /// with and without a 32-column tail.
    #[test]
    fn column_phases_are_the_same_with_and_without_avx512() {
        for w in [1usize, 2, 31, 32, 33, 64, 77, 160] {
            let x = Tensor::from_vec(2, 3, w, (0..2 * 3 * w).map(|i| i as f32).collect());
            let fast = split_columns(&x, 2).into_owned();
            let plain = crate::nn::ops::without_avx512(|| split_columns(&x, 2).into_owned());
            assert_eq!(fast.data, plain.data, "width {w}");
            let row: Vec<f32> = plain.data[..w].to_vec();
            let want: Vec<f32> = (0..w).step_by(2).chain((1..w).step_by(2)).map(|i| i as f32).collect();
            assert_eq!(row, want, "width {w}");
        }
    }
}

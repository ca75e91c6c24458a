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
//! With AVX2 + FMA alone a 6 x 16 micro-kernel does the same (`gemm/avx2.rs`); the portable
//! fallback is matrixmultiply on a materialised `B`.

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
        #[cfg(target_arch = "x86_64")]
        if s == 2 && super::avx2_allowed() {
            // SAFETY: the CPU has AVX2.
            unsafe { avx2::split_pairs(src, dst) };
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

/// A run of a column block of the im2col matrix along one output row: block columns
/// `[j, j + len)` are output pixels `(oy, ox..ox + len)`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Run {
    pub j: usize,
    pub oy: usize,
    pub ox: usize,
    pub len: usize,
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

    /// The runs of columns `[n0, n0 + cols)` of `B` along output rows, for [`Pixels::fill`]
    /// (none for `Rows`): (column in the block, output row, first output column, length). The
    /// same for every row of `B`, so made once per column block.
    pub(super) fn runs(&self, (n0, cols): (usize, usize)) -> Vec<Run> {
        let Pixels::Patches { first, wo, .. } = *self else {
            return Vec::new();
        };
        let mut runs = Vec::with_capacity(cols / wo.max(1) + 2);
        let (mut oy, mut ox) = ((first + n0) / wo, (first + n0) % wo);
        let mut j = 0;
        while j < cols {
            let run = (wo - ox).min(cols - j);
            runs.push(Run { j, oy, ox, len: run });
            j += run;
            (oy, ox) = (oy + 1, 0);
        }
        runs
    }

    /// Write rows `[k0, k0 + kc)`, columns `[n0, n0 + cols)` of `B` to `dst` (row stride `ld`;
    /// columns `cols..ld` of each row are zeroed when `ld > cols`). `taps`: [`Pixels::taps`];
    /// `runs`: [`Pixels::runs`] of the same columns.
    ///
    /// # Safety
    /// For `Rows`, the rows and columns read must be valid memory.
    ///
    /// `copy` moves one run (equal lengths): the runs are short, and LLVM turns a plain copy
    /// loop into a call to memcpy, which cost more than the copying (9% of a GY pass).
    #[inline(always)]
    pub(super) unsafe fn fill(
        &self,
        (taps, runs): (&[Tap], &[Run]),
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
            Pixels::Patches { x, s, split, .. } => {
                // Stride 1 reads the same with or without the split (its identity).
                assert!(split || s == 1, "the fp32 gather reads column-phase-split rows");
                debug_assert_eq!(runs.iter().map(|r| r.len).sum::<usize>(), cols, "runs of these columns");
                for kk in 0..kc {
                    let tap = &taps[k0 + kk];
                    let row = &mut dst[kk * ld..kk * ld + ld.max(cols)];
                    row.fill(0.0);
                    for &Run { j, oy, ox, len: run } in runs {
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

/// One `KC x NR` block of `B`, copied contiguous: rows of a map lie a plane apart, and at
/// strides near a multiple of 4 KiB they would fall into a few L1 sets and evict each other
/// (unpacked, the AVX-512 product ran at 77 GFLOP/s in GY instead of ~95).
#[repr(align(64))]
pub(super) struct Panel([f32; KC * NR]);

thread_local! {
    /// Each thread's panel, made once: a fresh 48 KiB panel per product, zeroed and then
    /// moved into place, cost 5% of a GY pass on a Zen 3 core. Every pass writes the rows
    /// and columns it reads (`Pixels::fill`), so what earlier products left does not matter.
    static PANEL: std::cell::RefCell<Box<Panel>> = std::cell::RefCell::new(Box::new(Panel([0.0; KC * NR])));
}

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
            PANEL.with_borrow_mut(|panel| unsafe { avx512::product(self, b, n, c, ldc, bias, act, panel) });
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if super::avx2_allowed() {
            // SAFETY: the CPU has AVX2 and FMA; the pointers are the caller's promise.
            PANEL.with_borrow_mut(|panel| unsafe { avx2::product(self, b, n, c, ldc, bias, act, panel) });
            return;
        }
        let materialised;
        let (b, ldb) = match b {
            Pixels::Rows { ptr, ld } => (ptr, ld),
            patches => {
                let mut all = vec![0.0f32; self.k * n];
                let (taps, runs) = (patches.taps(self.k), patches.runs((0, n)));
                // SAFETY: patches read only the tensor they borrow.
                unsafe {
                    patches.fill((&taps, &runs), (0, self.k), (0, n), &mut all, n, |d, s| {
                        d.copy_from_slice(s)
                    })
                };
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
pub(super) mod avx2;
#[cfg(target_arch = "x86_64")]
pub(super) mod avx512;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::ops::{with_simd_cap, Simd};

    #[test]
    fn the_product_equals_the_definition_across_blocks_and_tails() {
        // m not a multiple of MR, k over two KC passes, n with a partial last block.
        for &(m, k, n) in &[(13usize, 400usize, 83usize), (6, 192, 64), (1, 1, 1), (7, 5, 130)] {
            let a: Vec<f32> = (0..m * k).map(|i| ((i * 7919) % 23) as f32 * 0.05 - 0.5).collect();
            let b: Vec<f32> = (0..k * n).map(|i| ((i * 104729) % 31) as f32 * 0.03 - 0.4).collect();
            let bias: Vec<f32> = (0..m).map(|i| i as f32 * 0.1).collect();
            let packed = PackedWeights::new(m, k, &a);
            // Every kernel the CPU has, down to the portable one.
            for cap in [Simd::Avx512, Simd::Avx2, Simd::Portable] {
                let mut c = vec![f32::NAN; m * n];
                // SAFETY: b is k x n, c is m x n.
                with_simd_cap(cap, || unsafe {
                    packed.product(
                        Pixels::Rows { ptr: b.as_ptr(), ld: n },
                        n,
                        c.as_mut_ptr(),
                        n,
                        &bias,
                        Act::None,
                    )
                });
                for i in 0..m {
                    for j in 0..n {
                        let want: f64 =
                            bias[i] as f64 + (0..k).map(|t| a[i * k + t] as f64 * b[t * n + j] as f64).sum::<f64>();
                        let got = c[i * n + j] as f64;
                        assert!(
                            (got - want).abs() < 1e-4 * (1.0 + want.abs()),
                            "{cap:?} {m}x{k}x{n} at ({i}, {j}): {got} vs {want}"
                        );
                    }
                }
            }
        }
    }

    /// The vector split of stride 2 and the element loop give the same phases, for widths
    /// with and without a 32-column tail.
    #[test]
    fn column_phases_are_the_same_with_every_kernel() {
        for w in [1usize, 2, 15, 16, 17, 31, 32, 33, 64, 77, 160] {
            let x = Tensor::from_vec(2, 3, w, (0..2 * 3 * w).map(|i| i as f32).collect());
            let fast = split_columns(&x, 2).into_owned();
            let plain = with_simd_cap(Simd::Portable, || split_columns(&x, 2).into_owned());
            let avx2 = with_simd_cap(Simd::Avx2, || split_columns(&x, 2).into_owned());
            assert_eq!(fast.data, plain.data, "width {w}");
            assert_eq!(avx2.data, plain.data, "width {w}");
            let row: Vec<f32> = plain.data[..w].to_vec();
            let want: Vec<f32> = (0..w).step_by(2).chain((1..w).step_by(2)).map(|i| i as f32).collect();
            assert_eq!(row, want, "width {w}");
        }
    }
}

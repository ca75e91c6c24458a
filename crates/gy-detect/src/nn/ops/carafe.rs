//! CARAFE (content-aware reassembly of features) up-sampling: a reassembly kernel of
//! `k_up x k_up` taps is predicted for every output pixel (compressor 1x1 conv, encoder conv,
//! pixel shuffle, softmax), then each output is the kernel-weighted sum of the input's
//! `k_up x k_up` neighbourhood around its source pixel.
//!
//! The reassembly is the costly part on a CPU (PyTorch's unfold materialises every
//! neighbourhood). Here each input row is up-sampled (nearest) once into a zero-padded line, so
//! every tap becomes a plain multiply-add of a shifted line with a weight row: contiguous and
//! vectorised, no per-element bounds tests. Channels are shared out to the rayon pool.

use rayon::prelude::*;

use super::{fast_exp, fast_path, Conv, Kernel};
use crate::nn::tensor::Tensor;

pub fn carafe(x: &Tensor, comp: &Conv, enc: &Conv, scale: usize, k_up: usize) -> Tensor {
    let kernels = enc.forward(&comp.forward(x));
    let weights = fast_path::<Weights, _>((&kernels, (x.h, x.w), scale, k_up));
    let (h2, w2) = (x.h * scale, x.w * scale);
    let mut out = Tensor::zeros(x.c, h2, w2);
    #[cfg(target_arch = "x86_64")]
    {
        type Block = unsafe fn(&[f32], (usize, usize), &[f32], (usize, usize), &mut [f32], &mut [f32]);
        // The register kernels, for blocks of CHANNELS channels and for single ones.
        let kernels: Option<(Block, Block)> = if super::avx512_allowed() {
            Some((avx512::reassemble::<CHANNELS>, avx512::reassemble::<1>))
        } else if super::avx2_allowed() {
            Some((avx2::reassemble::<CHANNELS>, avx2::reassemble::<1>))
        } else {
            None
        };
        if let Some((block_of, single)) = kernels {
            let len = lines_len((x.h, x.w), scale, k_up);
            out.data.par_chunks_mut(CHANNELS * h2 * w2).enumerate().for_each_init(
                || vec![0.0f32; CHANNELS * len],
                |lines, (b, dst)| {
                    let channels = dst.len() / (h2 * w2);
                    let src = &x.data[b * CHANNELS * x.h * x.w..][..channels * x.h * x.w];
                    // SAFETY: the CPU has the kernels' instructions (checked just above).
                    unsafe {
                        if channels == CHANNELS {
                            block_of(src, (x.h, x.w), &weights, (scale, k_up), dst, lines)
                        } else {
                            for ((s, d), l) in src
                                .chunks_exact(x.h * x.w)
                                .zip(dst.chunks_exact_mut(h2 * w2))
                                .zip(lines.chunks_exact_mut(len))
                            {
                                single(s, (x.h, x.w), &weights, (scale, k_up), d, l)
                            }
                        }
                    }
                },
            );
            return out;
        }
    }
    out.data
        .par_chunks_mut(h2 * w2)
        .enumerate()
        .for_each(|(c, dst)| fast_path::<Reassemble, _>((x.plane(c), (x.h, x.w), &weights, scale, k_up, dst)));
    out
}

#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
/// Values of a channel's up-sampled lines: `h + 2r` input rows (r = k_up / 2, zero rows
/// above and below), each up-sampled to `w * scale` columns with `scale * r` zeros on
/// either side.
fn lines_len((h, w): (usize, usize), scale: usize, k_up: usize) -> usize {
    let r = k_up / 2;
    (h + 2 * r) * (w * scale + 2 * scale * r)
}

#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
/// Channels reassembled together: each tap's weights are loaded once for all of them.
const CHANNELS: usize = 4;

/// Check a block's buffers and fill its lines: `lines[c][(y + r) * lw + pad + j]` is channel
/// c's input row y up-sampled to output column j (`r = k_up / 2`, `pad = scale * r`). Returns
/// the taps, the line width `lw` and a channel's `lines_len`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn fill_lines<const C: usize>(
    src: &[f32],
    (h, w): (usize, usize),
    weights: &[f32],
    (scale, k_up): (usize, usize),
    dst: &[f32],
    lines: &mut [f32],
) -> (usize, usize, usize) {
    let (taps, r) = (k_up * k_up, k_up / 2);
    let (w2, pad) = (w * scale, scale * r);
    let lw = w2 + 2 * pad;
    let len = lines_len((h, w), scale, k_up);
    let plane = h * w;
    assert_eq!(lines.len(), C * len, "the lines buffers");
    assert_eq!(src.len(), C * plane, "C input planes");
    assert_eq!(dst.len(), C * h * scale * w2, "C output planes");
    assert_eq!(weights.len(), h * scale * taps * w2, "the tap weights");
    for (c, lines) in lines.chunks_exact_mut(len).enumerate() {
        for (y, row) in src[c * plane..(c + 1) * plane].chunks_exact(w).enumerate() {
            let line = &mut lines[(y + r) * lw + pad..][..w2];
            for (d, &v) in line.chunks_exact_mut(scale).zip(row) {
                d.fill(v);
            }
        }
    }
    (taps, lw, len)
}

/// The reassembly with the sums of all taps held in registers: per output row and block of
/// four channels, 25 taps of multiply-adds into at most two vectors a channel, one store. The portable version below adds each
/// tap into the output row in memory, which on GY's 20- and 40-wide rows was mostly loop
/// overhead and loads and stores of the row (~5 GFLOP/s).
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::fill_lines;

    /// `C` channels (planes back to back in `src` and `dst`), as `super::reassemble`; `lines`
    /// is a zeroed buffer of `C * lines_len` values that earlier blocks may have used (they
    /// write only the cells written here, so the padding stays zero).
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn reassemble<const C: usize>(
        src: &[f32],
        (h, w): (usize, usize),
        weights: &[f32],
        (scale, k_up): (usize, usize),
        dst: &mut [f32],
        lines: &mut [f32],
    ) {
        let (taps, lw, len) = fill_lines::<C>(src, (h, w), weights, (scale, k_up), dst, lines);
        let w2 = w * scale;
        let out_plane = h * scale * w2;
        for i in 0..h * scale {
            let wrows = &weights[i * taps * w2..(i + 1) * taps * w2];
            let mut j0 = 0;
            while j0 < w2 {
                let n = (w2 - j0).min(32);
                let masks: [__mmask16; 2] =
                    std::array::from_fn(|v| ((1u32 << n.saturating_sub(16 * v).min(16)) - 1) as __mmask16);
                let vectors = n.div_ceil(16);
                let mut acc = [[_mm512_setzero_ps(); 2]; C];
                for ky in 0..k_up {
                    // Tap row ky of output row i reads input row i / scale + ky - r: line
                    // i / scale + ky of the padded buffers.
                    let row = (i / scale + ky) * lw;
                    for kx in 0..k_up {
                        // Tap column kx of output column j: the line at j + kx * scale (the
                        // up-sampled neighbour kx - r input columns away).
                        let at = row + kx * scale + j0;
                        let wts = &wrows[(ky * k_up + kx) * w2 + j0..][..n];
                        for v in 0..vectors {
                            // SAFETY: the masks cover the `n` values of `wts` and of each
                            // channel's line from `at` (inside its buffer: at + n <= len).
                            unsafe {
                                let wt = _mm512_maskz_loadu_ps(masks[v], wts.as_ptr().add(16 * v));
                                for (c, acc) in acc.iter_mut().enumerate() {
                                    let line = &lines[c * len + at..c * len + at + n];
                                    let x = _mm512_maskz_loadu_ps(masks[v], line.as_ptr().add(16 * v));
                                    acc[v] = _mm512_fmadd_ps(wt, x, acc[v]);
                                }
                            }
                        }
                    }
                }
                for (c, acc) in acc.iter().enumerate() {
                    let out = &mut dst[c * out_plane + i * w2 + j0..][..n];
                    for v in 0..vectors {
                        // SAFETY: the mask covers the outputs of vector v among the `n`.
                        unsafe { _mm512_mask_storeu_ps(out.as_mut_ptr().add(16 * v), masks[v], acc[v]) };
                    }
                }
                j0 += n;
            }
        }
    }
}

/// The same in AVX2 registers: 16 columns (two vectors) of four channels, 8 accumulators.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::fill_lines;

    /// As the AVX-512 `reassemble`.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn reassemble<const C: usize>(
        src: &[f32],
        (h, w): (usize, usize),
        weights: &[f32],
        (scale, k_up): (usize, usize),
        dst: &mut [f32],
        lines: &mut [f32],
    ) {
        let (taps, lw, len) = fill_lines::<C>(src, (h, w), weights, (scale, k_up), dst, lines);
        let w2 = w * scale;
        let out_plane = h * scale * w2;
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        for i in 0..h * scale {
            let wrows = &weights[i * taps * w2..(i + 1) * taps * w2];
            let mut j0 = 0;
            while j0 < w2 {
                let n = (w2 - j0).min(16);
                let masks: [__m256i; 2] = std::array::from_fn(|v| {
                    _mm256_cmpgt_epi32(_mm256_set1_epi32(n.saturating_sub(8 * v) as i32), lanes)
                });
                let vectors = n.div_ceil(8);
                let mut acc = [[_mm256_setzero_ps(); 2]; C];
                for ky in 0..k_up {
                    // Line i / scale + ky of the padded buffers (see the AVX-512 kernel).
                    let row = (i / scale + ky) * lw;
                    for kx in 0..k_up {
                        let at = row + kx * scale + j0;
                        let wts = &wrows[(ky * k_up + kx) * w2 + j0..][..n];
                        for v in 0..vectors {
                            // SAFETY: the masks cover the `n` values of `wts` and of each
                            // channel's line from `at` (inside its buffer: at + n <= len).
                            unsafe {
                                let wt = _mm256_maskload_ps(wts.as_ptr().add(8 * v), masks[v]);
                                for (c, acc) in acc.iter_mut().enumerate() {
                                    let line = &lines[c * len + at..c * len + at + n];
                                    let x = _mm256_maskload_ps(line.as_ptr().add(8 * v), masks[v]);
                                    acc[v] = _mm256_fmadd_ps(wt, x, acc[v]);
                                }
                            }
                        }
                    }
                }
                for (c, acc) in acc.iter().enumerate() {
                    let out = &mut dst[c * out_plane + i * w2 + j0..][..n];
                    for v in 0..vectors {
                        // SAFETY: the whole vector or the mask lies among the `n` outputs;
                        // masked stores only at the edge (they are slow on AMD's cores).
                        unsafe {
                            if n >= 8 * (v + 1) {
                                _mm256_storeu_ps(out.as_mut_ptr().add(8 * v), acc[v]);
                            } else {
                                _mm256_maskstore_ps(out.as_mut_ptr().add(8 * v), masks[v], acc[v]);
                            }
                        }
                    }
                }
                j0 += n;
            }
        }
    }
}

struct Weights;
type WeightsArgs<'a> = (&'a Tensor, (usize, usize), usize, usize);

impl<'a> Kernel<WeightsArgs<'a>> for Weights {
    type Output = Vec<f32>;
    #[inline(always)]
    fn run(args: WeightsArgs<'a>) -> Vec<f32> {
        reassembly_weights(args)
    }
}

struct Reassemble;
type ReassembleArgs<'a> = (&'a [f32], (usize, usize), &'a [f32], usize, usize, &'a mut [f32]);

impl<'a> Kernel<ReassembleArgs<'a>> for Reassemble {
    type Output = ();
    #[inline(always)]
    fn run(args: ReassembleArgs<'a>) {
        reassemble(args)
    }
}

/// Softmax-normalised tap weights laid out `[output row][tap][output column]`, so one output
/// row's weights for every tap are one contiguous block. PixelShuffle: tap `t` at output
/// `(i, j)` is encoder channel `t * s^2 + (i % s) * s + (j % s)` at `(i / s, j / s)`.
#[inline(always)]
fn reassembly_weights((kernels, (h, w), scale, k_up): WeightsArgs) -> Vec<f32> {
    let taps = k_up * k_up;
    let (h2, w2) = (h * scale, w * scale);
    let plane = h * w;
    let mut weights = vec![0.0f32; h2 * taps * w2];
    let mut max = vec![0.0f32; w2];
    let mut sum = vec![0.0f32; w2];
    for (i, block) in weights.chunks_mut(taps * w2).enumerate() {
        let (y, sub_row) = (i / scale, i % scale);
        for (t, row) in block.chunks_mut(w2).enumerate() {
            for sub_col in 0..scale {
                let channel = t * scale * scale + sub_row * scale + sub_col;
                let src = &kernels.data[channel * plane + y * w..][..w];
                for (xs, &v) in src.iter().enumerate() {
                    row[xs * scale + sub_col] = v;
                }
            }
        }
        max.fill(f32::NEG_INFINITY);
        for row in block.chunks(w2) {
            max.iter_mut().zip(row).for_each(|(m, &v)| *m = m.max(v));
        }
        sum.fill(0.0);
        for row in block.chunks_mut(w2) {
            for ((v, &m), s) in row.iter_mut().zip(&max).zip(sum.iter_mut()) {
                *v = fast_exp(*v - m);
                *s += *v;
            }
        }
        sum.iter_mut().for_each(|s| *s = 1.0 / *s);
        for row in block.chunks_mut(w2) {
            row.iter_mut().zip(&sum).for_each(|(v, &inv)| *v *= inv);
        }
    }
    weights
}

/// One channel: `dst[i][j] = sum over taps (dy, dx) of weight * src[i / s + dy][j / s + dx]`.
#[inline(always)]
fn reassemble((src, (h, w), weights, scale, k_up, dst): ReassembleArgs) {
    let taps = k_up * k_up;
    let r = k_up / 2;
    let w2 = w * scale;
    // `line[pad + j]` is the input row up-sampled to output column j; zeros outside, so the
    // shift by `scale * dx` of tap dx reads padding where the neighbourhood leaves the map.
    let pad = scale * r;
    let mut line = vec![0.0f32; w2 + 2 * pad];
    for y in 0..h {
        for (xs, &v) in src[y * w..(y + 1) * w].iter().enumerate() {
            line[pad + xs * scale..pad + (xs + 1) * scale].fill(v);
        }
        // Output rows i with i / s + dy == y for some tap row dy in [-r, r].
        for ky in 0..k_up {
            let Some(base) = (y + r).checked_sub(ky) else {
                continue;
            };
            for i in base * scale..((base + 1) * scale).min(h * scale) {
                let drow = &mut dst[i * w2..(i + 1) * w2];
                for kx in 0..k_up {
                    let wrow = &weights[(i * taps + ky * k_up + kx) * w2..][..w2];
                    let shifted = &line[kx * scale..kx * scale + w2];
                    for ((d, &wt), &v) in drow.iter_mut().zip(wrow).zip(shifted) {
                        *d += wt * v;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::conv::tests::{max_error, random_conv};
    use super::super::{with_simd_cap, Simd};
    use super::*;

    /// CARAFE as written in the paper's reference code: per output pixel, softmax over the
    /// pixel-shuffled kernel, then the weighted neighbourhood of the source pixel.
    fn naive(x: &Tensor, comp: &Conv, enc: &Conv, s: usize, k_up: usize) -> Tensor {
        let kernels = enc.forward(&comp.forward(x));
        let (h2, w2, r) = (x.h * s, x.w * s, (k_up / 2) as isize);
        let mut out = Tensor::zeros(x.c, h2, w2);
        for i in 0..h2 {
            for j in 0..w2 {
                let logits: Vec<f64> = (0..k_up * k_up)
                    .map(|t| {
                        let ch = t * s * s + (i % s) * s + j % s;
                        kernels.data[(ch * x.h + i / s) * x.w + j / s] as f64
                    })
                    .collect();
                let m = logits.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let total: f64 = logits.iter().map(|v| (v - m).exp()).sum();
                for c in 0..x.c {
                    let mut acc = 0.0f64;
                    for (t, l) in logits.iter().enumerate() {
                        let yy = (i / s) as isize + (t / k_up) as isize - r;
                        let xx = (j / s) as isize + (t % k_up) as isize - r;
                        if yy >= 0 && xx >= 0 && (yy as usize) < x.h && (xx as usize) < x.w {
                            let v = x.data[(c * x.h + yy as usize) * x.w + xx as usize] as f64;
                            acc += (l - m).exp() / total * v;
                        }
                    }
                    out.data[(c * h2 + i) * w2 + j] = acc as f32;
                }
            }
        }
        out
    }

    #[test]
    fn reassembly_equals_the_definition() {
        for (h, w, s, k_up) in [(5, 7, 2, 5), (1, 1, 2, 5), (4, 3, 2, 3), (3, 4, 3, 3), (4, 13, 2, 5)] {
            let (comp, mut rnd) = random_conv((6, 4, 1, 1, 0, 1), 7);
            let (enc, _) = random_conv((4, s * s * k_up * k_up, 3, 1, 1, 1), 8);
            let x = Tensor::from_vec(6, h, w, (0..6 * h * w).map(|_| rnd()).collect());
            let want = naive(&x, &comp, &enc, s, k_up);
            // Every kernel the CPU has, and the portable one. (Six channels: a block of four
            // and two single ones.)
            // On one thread: the cap holds for the calling thread only.
            let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
            for cap in [Simd::Avx512, Simd::Avx2, Simd::Portable] {
                let out = one.install(|| with_simd_cap(cap, || carafe(&x, &comp, &enc, s, k_up)));
                let err = max_error(&out, &want);
                assert!(err < 1e-5, "{cap:?} {h}x{w} s{s} k{k_up}: {err}");
            }
        }
    }
}

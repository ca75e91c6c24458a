//! Convolution with folded BatchNorm, bias and activation: dense and grouped filters as
//! im2col + GEMM over bands of output rows, depthwise filters by a direct kernel.
//!
//! Bands keep a band's column block and its outputs in L2 while the GEMM reads and the
//! epilogue (bias + SiLU) rewrites them, and they are what the rayon pool shares out: every
//! stage of a band runs on one thread, so threads scale where splitting only the GEMM did not.

use rayon::prelude::*;

use super::gemm::{split_columns, PackedWeights, Pixels};
use super::{depthwise, Act};
use crate::nn::tensor::Tensor;

/// A convolution's geometry, named as torch.nn.Conv2d's arguments.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvShape {
    pub c1: usize,
    pub c2: usize,
    pub k: usize,
    pub s: usize,
    pub p: usize,
    pub g: usize,
}

/// A convolution with its bias (BatchNorm folded in where there was one) and activation.
#[derive(Debug, Clone)]
pub struct Conv {
    pub c1: usize,
    pub c2: usize,
    pub k: usize,
    pub s: usize,
    pub p: usize,
    pub g: usize,
    /// `c2 x (c1 / g) x k x k`.
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
    pub act: Act,
    /// Per group, the weights packed for the product (empty for depthwise filters).
    packed: Vec<PackedWeights>,
}

/// Bytes of column block plus outputs one band aims at (about half an L2 of these Xeons).
const BAND_BYTES: usize = 768 << 10;
/// Below this many multiply-adds a layer runs on the calling thread. Measured on the 2-vCPU
/// VM with GY at 320x256 and 640x640, two threads (docs/BENCHMARKS.md): thresholds of 2^18
/// to 2^24 all beat 2^27 by 20-25% (fp32) and ~8% (bf16); 2^22 keeps the smallest layers,
/// whose work is shorter than waking the pool, on one thread. (A first measurement, when
/// the VM's two vCPUs slowed each other's AVX-512 work, had favoured 2^27.)
const PARALLEL_MACS: usize = 1 << 22;

/// The output buffer shared by the bands; each band writes only its own columns.
#[derive(Clone, Copy)]
struct BandOutput(*mut f32);
// SAFETY: bands write disjoint column ranges of the buffer (see `Conv::forward`).
unsafe impl Send for BandOutput {}
unsafe impl Sync for BandOutput {}

impl BandOutput {
    /// A method, not the field, so that closures capture the whole (Sync) wrapper.
    fn at(self, offset: usize) -> *mut f32 {
        self.0.wrapping_add(offset)
    }
}

impl Conv {
    pub fn new(shape: ConvShape, weight: Vec<f32>, bias: Vec<f32>, act: Act) -> Conv {
        let ConvShape { c1, c2, k, s, p, g } = shape;
        assert_eq!(weight.len(), c2 * (c1 / g) * k * k, "weights are c2 x c1/g x k x k");
        assert_eq!(bias.len(), c2, "one bias per output channel");
        let depthwise = g == c1 && c1 == c2;
        let (cout, kdim) = (c2 / g, (c1 / g) * k * k);
        let packed = if depthwise {
            Vec::new()
        } else {
            weight
                .chunks(cout * kdim)
                .map(|group| PackedWeights::new(cout, kdim, group))
                .collect()
        };
        Conv {
            c1,
            c2,
            k,
            s,
            p,
            g,
            weight,
            bias,
            act,
            packed,
        }
    }

    /// Fold `bn = (gamma, beta, mean, var)` into a bias-free convolution's weights.
    pub fn folded(shape: ConvShape, weight: &[f32], bn: [&[f32]; 4], eps: f32, act: Act) -> Conv {
        let [gamma, beta, mean, var] = bn;
        let per = (shape.c1 / shape.g) * shape.k * shape.k;
        let mut w = weight.to_vec();
        let mut bias = vec![0.0f32; shape.c2];
        for o in 0..shape.c2 {
            let scale = gamma[o] / (var[o] + eps).sqrt();
            for v in &mut w[o * per..(o + 1) * per] {
                *v *= scale;
            }
            bias[o] = beta[o] - mean[o] * scale;
        }
        Conv::new(shape, w, bias, act)
    }

    /// Run this convolution's product in bf16 on AMX tiles (dense and grouped filters; the
    /// depthwise kernel stays fp32). The caller checked [`super::amx::available`].
    /// (Small layers too: on GY at 320x256 leaving those under 32, 48 or 64 output channels
    /// on fp32 made no measurable difference.)
    pub fn use_bf16(&mut self) {
        for p in &mut self.packed {
            p.use_bf16();
        }
    }

    pub fn out_size(&self, h: usize, w: usize) -> (usize, usize) {
        (
            (h + 2 * self.p - self.k) / self.s + 1,
            (w + 2 * self.p - self.k) / self.s + 1,
        )
    }

    pub fn forward(&self, x: &Tensor) -> Tensor {
        self.forward_reserving(x, 0)
    }

    /// [`Conv::forward`] into a tensor with room for `extra` more values (for a
    /// [`Tensor::append`] after it; depthwise filters ignore it).
    pub fn forward_reserving(&self, x: &Tensor, extra: usize) -> Tensor {
        assert_eq!(x.c, self.c1, "convolution input channels");
        let (ho, wo) = self.out_size(x.h, x.w);
        if self.g == self.c1 && self.c1 == self.c2 {
            return depthwise::forward(self, x, ho, wo);
        }
        let n = ho * wo;
        let (cin, cout) = (self.c1 / self.g, self.c2 / self.g);
        let kdim = cin * self.k * self.k;
        // A 1x1, stride-1 convolution multiplies the input itself: no column block.
        let direct = self.k == 1 && self.s == 1 && self.p == 0;
        let threads = rayon::current_num_threads();
        let parallel = threads > 1 && self.c2 * kdim * n >= PARALLEL_MACS;
        let column_bytes = 4 * (if direct { 0 } else { kdim } + self.c2);
        let mut rows = (BAND_BYTES / column_bytes / wo).clamp(1, ho);
        if parallel {
            // At least two bands a thread, so that a slow band does not leave a core idle.
            rows = rows.min(ho.div_ceil(2 * threads)).max(1);
        }
        let bands = ho.div_ceil(rows);
        // Strided k x k products read column-phase-split rows, except where the kernel gathers
        // stride 2 itself (bf16).
        let split = !direct && self.s > 1 && !(self.s == 2 && self.packed.iter().all(|p| p.reads_stride2_plain()));
        let input = if split {
            split_columns(x, self.s)
        } else {
            std::borrow::Cow::Borrowed(x)
        };
        let write = |out: *mut f32| {
            let output = BandOutput(out);
            let band = |b: usize| {
                let (y0, y1) = (b * rows, ((b + 1) * rows).min(ho));
                let (c0, width) = (y0 * wo, (y1 - y0) * wo);
                for (grp, weights) in self.packed.iter().enumerate() {
                    let bias = &self.bias[grp * cout..(grp + 1) * cout];
                    // Rows [grp * cout, (grp + 1) * cout) x columns [c0, c0 + width) of the c2 x n
                    // output; no other band writes these columns.
                    let dst = output.at(grp * cout * n + c0);
                    let pixels = if direct {
                        Pixels::Rows {
                            ptr: x.data[grp * cin * n + c0..].as_ptr(),
                            ld: n,
                        }
                    } else {
                        Pixels::Patches {
                            x: &input,
                            c0: grp * cin,
                            first: c0,
                            k: self.k,
                            s: self.s,
                            p: self.p,
                            wo,
                            split,
                        }
                    };
                    // SAFETY: direct rows are cin rows of `width` at stride n from channel grp * cin,
                    // column c0 (inside `x`); `dst` as above.
                    unsafe { weights.product(pixels, width, dst, n, bias, self.act) };
                }
            };
            if parallel && bands > 1 {
                (0..bands).into_par_iter().for_each(band);
            } else {
                (0..bands).for_each(band);
            }
        };
        // SAFETY: the bands cover every output row, the groups every channel, and each product
        // writes all its rows and columns.
        unsafe { Tensor::written_by_reserving(self.c2, ho, wo, extra, write) }
    }
}

/// The range of output columns `[lo, hi)` whose tap at offset `off` (= kx - p) falls inside a
/// row of `w` input pixels, with stride `s` and `wo` outputs.
#[inline(always)]
pub(super) fn valid_columns(off: isize, s: usize, w: usize, wo: usize) -> (usize, usize) {
    let lo = if off < 0 { ((-off) as usize).div_ceil(s) } else { 0 };
    let last = w as isize - 1 - off;
    let hi = if last < 0 { 0 } else { (last as usize / s + 1).min(wo) };
    (lo.min(hi), hi)
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::nn::ops::{with_simd_cap, Simd};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    pub fn naive(x: &Tensor, c: &Conv) -> Tensor {
        let (ho, wo) = c.out_size(x.h, x.w);
        let mut out = Tensor::zeros(c.c2, ho, wo);
        let (cin, cout) = (c.c1 / c.g, c.c2 / c.g);
        for o in 0..c.c2 {
            let grp = o / cout;
            for oy in 0..ho {
                for ox in 0..wo {
                    let mut acc = c.bias[o] as f64;
                    for ci in 0..cin {
                        for ky in 0..c.k {
                            for kx in 0..c.k {
                                let (iy, ix) = (
                                    (oy * c.s + ky) as isize - c.p as isize,
                                    (ox * c.s + kx) as isize - c.p as isize,
                                );
                                if iy >= 0 && ix >= 0 && (iy as usize) < x.h && (ix as usize) < x.w {
                                    acc += (x.data[((grp * cin + ci) * x.h + iy as usize) * x.w + ix as usize]
                                        * c.weight[((o * cin + ci) * c.k + ky) * c.k + kx])
                                        as f64;
                                }
                            }
                        }
                    }
                    let acc = acc as f32;
                    out.data[(o * ho + oy) * wo + ox] = if c.act == Act::Silu {
                        super::super::silu(acc)
                    } else {
                        acc
                    };
                }
            }
        }
        out
    }

    pub fn random_conv(shape: (usize, usize, usize, usize, usize, usize), seed: u64) -> (Conv, impl FnMut() -> f32) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut rnd = move || rng.gen::<f32>() - 0.5;
        let (c1, c2, k, s, p, g) = shape;
        let weight = (0..c2 * (c1 / g) * k * k).map(|_| rnd()).collect();
        let bias = (0..c2).map(|_| rnd()).collect();
        let conv = Conv::new(ConvShape { c1, c2, k, s, p, g }, weight, bias, Act::Silu);
        (conv, rnd)
    }

    pub fn max_error(a: &Tensor, b: &Tensor) -> f32 {
        assert_eq!((a.c, a.h, a.w), (b.c, b.h, b.w));
        a.data
            .iter()
            .zip(&b.data)
            .map(|(u, v)| (u - v).abs())
            .fold(0.0f32, f32::max)
    }

    #[test]
    fn every_convolution_path_equals_the_definition() {
        let shapes = [
            (8, 16, 1, 1, 0, 1),
            (8, 16, 3, 2, 1, 1),
            (6, 6, 5, 1, 2, 6),
            (6, 6, 3, 2, 1, 6),
            (8, 4, 3, 1, 1, 2),
            (3, 8, 6, 2, 2, 1),
            (5, 5, 3, 1, 1, 5),
            (4, 4, 5, 2, 2, 4),
            // A depthwise size no kernel is specialised for (GY's are 3 and 5).
            (3, 3, 7, 1, 3, 3),
        ];
        // Sizes from a single pixel (all taps but the centre fall in the padding) to maps wide
        // enough for the vector kernels' interior, odd and even.
        for (h, w) in [(11, 13), (1, 1), (2, 3), (7, 40), (34, 67)] {
            for (i, &shape) in shapes.iter().enumerate() {
                let (conv, mut rnd) = random_conv(shape, 9 + i as u64);
                if (h + 2 * conv.p) < conv.k || (w + 2 * conv.p) < conv.k {
                    continue;
                }
                let x = Tensor::from_vec(conv.c1, h, w, (0..conv.c1 * h * w).map(|_| rnd()).collect());
                let want = naive(&x, &conv);
                // Every kernel the CPU has (a cap above it runs the widest it has).
                for cap in [Simd::Avx512, Simd::Avx2] {
                    let err = max_error(&with_simd_cap(cap, || conv.forward(&x)), &want);
                    assert!(err < 1e-5, "{cap:?} {shape:?} on {h}x{w}: {err}");
                }
            }
        }
    }

    #[test]
    fn the_portable_kernels_equal_the_definition_too() {
        for (i, &shape) in [
            (8, 16, 1, 1, 0, 1),
            (8, 16, 3, 2, 1, 1),
            (6, 6, 5, 1, 2, 6),
            (6, 6, 3, 2, 1, 6),
        ]
        .iter()
        .enumerate()
        {
            let (conv, mut rnd) = random_conv(shape, 70 + i as u64);
            let x = Tensor::from_vec(conv.c1, 21, 37, (0..conv.c1 * 21 * 37).map(|_| rnd()).collect());
            // The AVX2 kernels (where the CPU has AVX2) and the portable code.
            for cap in [Simd::Avx2, Simd::Portable] {
                let out = with_simd_cap(cap, || conv.forward(&x));
                assert!(max_error(&out, &naive(&x, &conv)) < 1e-5, "{cap:?} {shape:?}");
            }
        }
    }

    #[test]
    fn threads_and_bands_do_not_change_the_result() {
        // Each above PARALLEL_MACS, so split into bands shared between threads.
        for (i, (shape, (h, w))) in [
            ((32, 64, 3, 1, 1, 1), (160, 128)),
            ((128, 256, 1, 1, 0, 1), (80, 80)),
            ((256, 256, 5, 1, 2, 256), (160, 136)),
        ]
        .into_iter()
        .enumerate()
        {
            let (conv, mut rnd) = random_conv(shape, 40 + i as u64);
            let (ho, wo) = conv.out_size(h, w);
            assert!(conv.c2 * (conv.c1 / conv.g) * conv.k * conv.k * ho * wo >= PARALLEL_MACS);
            let x = Tensor::from_vec(conv.c1, h, w, (0..conv.c1 * h * w).map(|_| rnd()).collect());
            let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
            let three = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
            let (a, b) = (one.install(|| conv.forward(&x)), three.install(|| conv.forward(&x)));
            assert_eq!(a, b, "{shape:?}");
            assert!(max_error(&a, &naive(&x, &conv)) < 1e-4, "{shape:?}");
        }
    }
}

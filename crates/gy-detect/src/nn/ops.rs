//! Kernels: convolution (folded BatchNorm, bias, SiLU) by im2col + GEMM or directly for
//! depthwise filters, max-pooling, nearest up-sampling, SiLU.

use super::tensor::Tensor;

/// Run `f` compiled for AVX2 and FMA when the CPU has them (detected at run time), else as
/// compiled for the baseline: `f`'s loops must be `#[inline(always)]` code so that they are
/// vectorised for the wider registers inside this copy.
#[inline(always)]
fn fast_path<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2,fma")]
        unsafe fn wide<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above).
            return unsafe { wide(f) };
        }
    }
    f()
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Act {
    None,
    Silu,
}

/// `e^x` to ~2 ulp (Cephes' `expf` polynomial) in plain arithmetic, so loops over it
/// vectorise; libm's `expf` is a call per element and took 8% of a GY forward pass.
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23: adding it rounds to the nearest integer
    let x = x.clamp(-87.0, 88.0);
    let shifted = x * LOG2E + MAGIC;
    // The rounded integer sits in the low mantissa bits of `shifted` (no float-to-int
    // conversion, which Rust saturates with scalar code).
    let n_int = shifted.to_bits() as i32 - 0x4B40_0000;
    let n = shifted - MAGIC;
    let r = x - n * 0.693_359_4 - n * -2.121_944_4e-4;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 0.166_666_65;
    p = p * r + 0.5;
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
}

/// `c[m x n] = a[m x k] . b[k x n]` (row-major, contiguous). With several threads in the
/// current rayon pool, the columns (pixels) are split between them: each packs only its part
/// of the big `b` (splitting rows instead would pack all of `b` once per thread).
fn gemm(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n);
    let threads = rayon::current_num_threads();
    let parts = if threads > 1 && m * n * k > 1 << 21 && n >= 64 * threads {
        threads
    } else {
        1
    };
    let cols = n.div_ceil(parts);
    let (ap, bp, cp) = (a.as_ptr() as usize, b.as_ptr() as usize, c.as_mut_ptr() as usize);
    let part = |t: usize| {
        let c0 = t * cols;
        let width = cols.min(n.saturating_sub(c0));
        if width == 0 {
            return;
        }
        // SAFETY: rows x k `a`, k x n `b` and m x n `c` are in bounds (asserted above); each
        // part writes the disjoint columns [c0, c0 + width) of `c`.
        unsafe {
            matrixmultiply::sgemm(
                m,
                k,
                width,
                1.0,
                ap as *const f32,
                k as isize,
                1,
                (bp as *const f32).add(c0),
                n as isize,
                1,
                0.0,
                (cp as *mut f32).add(c0),
                n as isize,
                1,
            );
        }
    };
    if parts == 1 {
        part(0);
    } else {
        rayon::scope(|s| {
            for t in 1..parts {
                s.spawn(move |_| part(t));
            }
            part(0);
        });
    }
}

impl Conv {
    /// Fold `bn = (gamma, beta, mean, var)` into a bias-free convolution's weights.
    #[allow(clippy::too_many_arguments)]
    pub fn folded(
        c1: usize,
        c2: usize,
        k: usize,
        s: usize,
        p: usize,
        g: usize,
        weight: &[f32],
        bn: [&[f32]; 4],
        eps: f32,
        act: Act,
    ) -> Conv {
        let [gamma, beta, mean, var] = bn;
        let per = (c1 / g) * k * k;
        let mut w = weight.to_vec();
        let mut bias = vec![0.0f32; c2];
        for o in 0..c2 {
            let scale = gamma[o] / (var[o] + eps).sqrt();
            for v in &mut w[o * per..(o + 1) * per] {
                *v *= scale;
            }
            bias[o] = beta[o] - mean[o] * scale;
        }
        Conv {
            c1,
            c2,
            k,
            s,
            p,
            g,
            weight: w,
            bias,
            act,
        }
    }

    pub fn out_size(&self, h: usize, w: usize) -> (usize, usize) {
        (
            (h + 2 * self.p - self.k) / self.s + 1,
            (w + 2 * self.p - self.k) / self.s + 1,
        )
    }

    pub fn forward(&self, x: &Tensor) -> Tensor {
        assert_eq!(x.c, self.c1, "convolution input channels");
        let (ho, wo) = self.out_size(x.h, x.w);
        let mut out = Tensor::zeros(self.c2, ho, wo);
        if self.g == 1 {
            if self.k == 1 && self.s == 1 && self.p == 0 {
                gemm(self.c2, self.c1, ho * wo, &self.weight, &x.data, &mut out.data);
            } else {
                let cols = im2col(x, self.k, self.s, self.p, ho, wo, 0, self.c1);
                gemm(
                    self.c2,
                    self.c1 * self.k * self.k,
                    ho * wo,
                    &self.weight,
                    &cols,
                    &mut out.data,
                );
            }
        } else if self.g == self.c1 && self.c1 == self.c2 {
            fast_path(|| depthwise(x, &self.weight, self.k, self.s, self.p, &mut out));
        } else {
            let (cin, cout) = (self.c1 / self.g, self.c2 / self.g);
            let per = cin * self.k * self.k;
            for grp in 0..self.g {
                let cols = im2col(x, self.k, self.s, self.p, ho, wo, grp * cin, cin);
                gemm(
                    cout,
                    per,
                    ho * wo,
                    &self.weight[grp * cout * per..(grp + 1) * cout * per],
                    &cols,
                    &mut out.data[grp * cout * ho * wo..(grp + 1) * cout * ho * wo],
                );
            }
        }
        let plane = ho * wo;
        let (bias, act) = (&self.bias, self.act);
        fast_path(|| {
            for (o, chunk) in out.data.chunks_mut(plane).enumerate() {
                let b = bias[o];
                match act {
                    Act::Silu => chunk.iter_mut().for_each(|v| *v = silu(*v + b)),
                    Act::None => chunk.iter_mut().for_each(|v| *v += b),
                }
            }
        });
        out
    }
}

/// Columns of the `cin` channels from `c0`: row `(c, ky, kx)`, column `(oy, ox)`.
#[allow(clippy::too_many_arguments)]
fn im2col(x: &Tensor, k: usize, s: usize, p: usize, ho: usize, wo: usize, c0: usize, cin: usize) -> Vec<f32> {
    let mut cols = vec![0.0f32; cin * k * k * ho * wo];
    for c in 0..cin {
        let src = x.plane(c0 + c);
        for ky in 0..k {
            for kx in 0..k {
                let row = &mut cols[((c * k + ky) * k + kx) * ho * wo..][..ho * wo];
                for oy in 0..ho {
                    let iy = (oy * s + ky) as isize - p as isize;
                    if iy < 0 || iy >= x.h as isize {
                        continue;
                    }
                    let srow = &src[iy as usize * x.w..(iy as usize + 1) * x.w];
                    let drow = &mut row[oy * wo..(oy + 1) * wo];
                    for (ox, d) in drow.iter_mut().enumerate() {
                        let ix = (ox * s + kx) as isize - p as isize;
                        if ix >= 0 && ix < x.w as isize {
                            *d = srow[ix as usize];
                        }
                    }
                }
            }
        }
    }
    cols
}

/// One filter per channel (channels spread over the rayon pool): for each tap, a
/// multiply-add of a shifted source row into the output row over the valid range only, so the
/// inner loop has no bounds tests and vectorises for stride 1.
#[inline(always)]
fn depthwise(x: &Tensor, weight: &[f32], k: usize, s: usize, p: usize, out: &mut Tensor) {
    use rayon::prelude::*;
    let (ho, wo) = (out.h, out.w);
    let (h, w) = (x.h as isize, x.w as isize);
    let per_channel = |(c, dst): (usize, &mut [f32])| {
        let src = x.plane(c);
        let wk = &weight[c * k * k..(c + 1) * k * k];
        for oy in 0..ho {
            let drow = &mut dst[oy * wo..(oy + 1) * wo];
            for ky in 0..k {
                let iy = (oy * s + ky) as isize - p as isize;
                if iy < 0 || iy >= h {
                    continue;
                }
                let srow = &src[iy as usize * x.w..(iy as usize + 1) * x.w];
                for kx in 0..k {
                    let wt = wk[ky * k + kx];
                    // Valid outputs: 0 <= ox * s + kx - p < w.
                    let off = kx as isize - p as isize;
                    let lo = if off < 0 { ((-off) as usize).div_ceil(s) } else { 0 };
                    let hi = (((w - 1 - off) / s as isize) + 1).clamp(0, wo as isize) as usize;
                    if lo >= hi {
                        continue;
                    }
                    let start = (lo * s) as isize + off;
                    if s == 1 {
                        let sr = &srow[start as usize..start as usize + (hi - lo)];
                        for (d, &v) in drow[lo..hi].iter_mut().zip(sr) {
                            *d += wt * v;
                        }
                    } else {
                        for (d, &v) in drow[lo..hi].iter_mut().zip(srow[start as usize..].iter().step_by(s)) {
                            *d += wt * v;
                        }
                    }
                }
            }
        }
    };
    // Threads only pay for themselves on big maps.
    if x.c * ho * wo * k * k > 1 << 20 && rayon::current_num_threads() > 1 {
        out.data.par_chunks_mut(ho * wo).enumerate().for_each(per_channel);
    } else {
        out.data.chunks_mut(ho * wo).enumerate().for_each(per_channel);
    }
}

/// Max-pooling with a `k x k` window, stride 1, padding `k / 2` (SPPF's).
pub fn maxpool_same(x: &Tensor, k: usize) -> Tensor {
    let r = (k / 2) as isize;
    let mut out = Tensor::zeros(x.c, x.h, x.w);
    for c in 0..x.c {
        let src = x.plane(c);
        for y in 0..x.h as isize {
            for xx in 0..x.w as isize {
                let mut m = f32::NEG_INFINITY;
                for dy in -r..=r {
                    let yy = y + dy;
                    if yy < 0 || yy >= x.h as isize {
                        continue;
                    }
                    for dx in -r..=r {
                        let xs = xx + dx;
                        if xs >= 0 && xs < x.w as isize {
                            m = m.max(src[yy as usize * x.w + xs as usize]);
                        }
                    }
                }
                out.data[c * x.h * x.w + y as usize * x.w + xx as usize] = m;
            }
        }
    }
    out
}

/// Nearest-neighbour up-sampling by an integer factor.
pub fn upsample_nearest(x: &Tensor, scale: usize) -> Tensor {
    let (h, w) = (x.h * scale, x.w * scale);
    let mut out = Tensor::zeros(x.c, h, w);
    for c in 0..x.c {
        let src = x.plane(c);
        for y in 0..h {
            for xx in 0..w {
                out.data[(c * h + y) * w + xx] = src[(y / scale) * x.w + xx / scale];
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(x: &Tensor, c: &Conv) -> Tensor {
        let (ho, wo) = c.out_size(x.h, x.w);
        let mut out = Tensor::zeros(c.c2, ho, wo);
        let (cin, cout) = (c.c1 / c.g, c.c2 / c.g);
        for o in 0..c.c2 {
            let grp = o / cout;
            for oy in 0..ho {
                for ox in 0..wo {
                    let mut acc = c.bias[o];
                    for ci in 0..cin {
                        for ky in 0..c.k {
                            for kx in 0..c.k {
                                let (iy, ix) = (
                                    (oy * c.s + ky) as isize - c.p as isize,
                                    (ox * c.s + kx) as isize - c.p as isize,
                                );
                                if iy >= 0 && ix >= 0 && (iy as usize) < x.h && (ix as usize) < x.w {
                                    acc += x.data[((grp * cin + ci) * x.h + iy as usize) * x.w + ix as usize]
                                        * c.weight[((o * cin + ci) * c.k + ky) * c.k + kx];
                                }
                            }
                        }
                    }
                    out.data[(o * ho + oy) * wo + ox] = if c.act == Act::Silu { silu(acc) } else { acc };
                }
            }
        }
        out
    }

    #[test]
    fn every_convolution_path_equals_the_definition() {
        let mut state = 9u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) - 0.5
        };
        for &(c1, c2, k, s, p, g) in &[
            (8, 16, 1, 1, 0, 1),
            (8, 16, 3, 2, 1, 1),
            (6, 6, 5, 1, 2, 6),
            (6, 6, 3, 2, 1, 6),
            (8, 4, 3, 1, 1, 2),
            (3, 8, 6, 2, 2, 1),
        ] {
            let x = Tensor::from_vec(c1, 11, 13, (0..c1 * 11 * 13).map(|_| rnd()).collect());
            let conv = Conv {
                c1,
                c2,
                k,
                s,
                p,
                g,
                weight: (0..c2 * (c1 / g) * k * k).map(|_| rnd()).collect(),
                bias: (0..c2).map(|_| rnd()).collect(),
                act: Act::Silu,
            };
            let (a, b) = (conv.forward(&x), naive(&x, &conv));
            assert_eq!((a.c, a.h, a.w), (b.c, b.h, b.w));
            let err = a
                .data
                .iter()
                .zip(&b.data)
                .map(|(u, v)| (u - v).abs())
                .fold(0.0f32, f32::max);
            assert!(err < 1e-5, "{c1}->{c2} k{k} s{s} g{g}: {err}");
        }
    }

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
    fn pooling_and_upsampling() {
        let x = Tensor::from_vec(1, 3, 3, (0..9).map(|v| v as f32).collect());
        assert_eq!(maxpool_same(&x, 5).data, vec![8.0; 9]);
        assert_eq!(
            maxpool_same(&x, 3).data,
            vec![4.0, 5.0, 5.0, 7.0, 8.0, 8.0, 7.0, 8.0, 8.0]
        );
        let u = upsample_nearest(&Tensor::from_vec(1, 1, 2, vec![1.0, 2.0]), 2);
        assert_eq!(u.data, vec![1.0, 1.0, 2.0, 2.0, 1.0, 1.0, 2.0, 2.0]);
    }
}

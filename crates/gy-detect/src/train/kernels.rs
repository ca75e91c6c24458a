//! The training pass's element-wise loops (SiLU forward and backward, BatchNorm's affine map
//! and its gradient) as [`Kernel`]s, so [`fast_path`] compiles them for AVX-512 where the CPU
//! has it, with the vectorisable `fast_exp` (libm's `expf` is a call per element).

use crate::nn::ops::{fast_exp, fast_path, Kernel};

struct SiluForward;
impl<'a> Kernel<&'a mut [f32]> for SiluForward {
    type Output = ();
    #[inline(always)]
    fn run(v: &'a mut [f32]) {
        v.iter_mut().for_each(|x| *x /= 1.0 + fast_exp(-*x));
    }
}

/// `x <- x * sigmoid(x)` in place.
pub fn silu_in_place(v: &mut [f32]) {
    fast_path::<SiluForward, _>(v)
}

struct SiluBackward;
impl<'a> Kernel<(&'a mut [f32], &'a [f32])> for SiluBackward {
    type Output = ();
    #[inline(always)]
    fn run((d, x): (&'a mut [f32], &'a [f32])) {
        d.iter_mut().zip(x).for_each(|(d, &v)| {
            let s = 1.0 / (1.0 + fast_exp(-v));
            *d *= s * (1.0 + v * (1.0 - s));
        });
    }
}

/// `d <- d * silu'(x)`.
pub fn silu_backward(d: &mut [f32], x: &[f32]) {
    fast_path::<SiluBackward, _>((d, x))
}

struct Affine;
impl<'a> Kernel<(&'a mut [f32], &'a [f32], f32, f32)> for Affine {
    type Output = ();
    #[inline(always)]
    fn run((out, x, scale, shift): (&'a mut [f32], &'a [f32], f32, f32)) {
        out.iter_mut().zip(x).for_each(|(o, &v)| *o = v * scale + shift);
    }
}

/// `out = x * scale + shift`.
pub fn affine(out: &mut [f32], x: &[f32], scale: f32, shift: f32) {
    fast_path::<Affine, _>((out, x, scale, shift))
}

struct BnSums;
impl<'a> Kernel<(&'a [f32], &'a [f32], f32)> for BnSums {
    type Output = (f32, f32);
    #[inline(always)]
    fn run((dy, x, mean): (&'a [f32], &'a [f32], f32)) -> (f32, f32) {
        // Sixteen partial sums: vectorisable, and the f32 error stays small over one plane.
        let (mut sd, mut sdx) = ([0.0f32; 16], [0.0f32; 16]);
        let n = dy.len() / 16 * 16;
        for (d, v) in dy[..n].chunks_exact(16).zip(x[..n].chunks_exact(16)) {
            for k in 0..16 {
                sd[k] += d[k];
                sdx[k] += d[k] * (v[k] - mean);
            }
        }
        let (mut a, mut b) = (sd.iter().sum::<f32>(), sdx.iter().sum::<f32>());
        for (d, v) in dy[n..].iter().zip(&x[n..]) {
            a += d;
            b += d * (v - mean);
        }
        (a, b)
    }
}

/// `(sum dy, sum dy * (x - mean))` over one plane.
pub fn bn_sums(dy: &[f32], x: &[f32], mean: f32) -> (f32, f32) {
    fast_path::<BnSums, _>((dy, x, mean))
}

struct BnBackward;
impl<'a> Kernel<(&'a mut [f32], &'a [f32], &'a [f32], [f32; 3])> for BnBackward {
    type Output = ();
    #[inline(always)]
    fn run((d, dy, x, [scale, a, b]): (&'a mut [f32], &'a [f32], &'a [f32], [f32; 3])) {
        for ((d, &g), &v) in d.iter_mut().zip(dy).zip(x) {
            *d = scale * (g - a - v * b);
        }
    }
}

/// BatchNorm's input gradient `scale * (dy - a - x * b)` (the caller folds mean and inverse
/// deviation into `a` and `b`).
pub fn bn_backward(d: &mut [f32], dy: &[f32], x: &[f32], scale: f32, a: f32, b: f32) {
    fast_path::<BnBackward, _>((d, dy, x, [scale, a, b]))
}

struct PlaneStats;
impl<'a> Kernel<&'a [f32]> for PlaneStats {
    type Output = (f64, f64);
    #[inline(always)]
    fn run(x: &'a [f32]) -> (f64, f64) {
        let (mut s, mut s2) = ([0.0f32; 16], [0.0f32; 16]);
        let n = x.len() / 16 * 16;
        for v in x[..n].chunks_exact(16) {
            for k in 0..16 {
                s[k] += v[k];
                s2[k] += v[k] * v[k];
            }
        }
        let (mut a, mut b) = (
            s.iter().map(|&v| v as f64).sum::<f64>(),
            s2.iter().map(|&v| v as f64).sum::<f64>(),
        );
        for &v in &x[n..] {
            a += v as f64;
            b += (v as f64) * (v as f64);
        }
        (a, b)
    }
}

/// `(sum x, sum x^2)` over one plane (f32 partial sums per lane, f64 across lanes).
pub fn plane_stats(x: &[f32]) -> (f64, f64) {
    fast_path::<PlaneStats, _>(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn silu_kernels_match_the_definition() {
        let x: Vec<f32> = (0..1000).map(|k| (k as f32 - 500.0) * 0.037).collect();
        let mut y = x.clone();
        silu_in_place(&mut y);
        let mut d = vec![1.0f32; x.len()];
        silu_backward(&mut d, &x);
        for ((&v, &yv), &dv) in x.iter().zip(&y).zip(&d) {
            let s = 1.0 / (1.0 + (-(v as f64)).exp());
            assert!((yv as f64 - v as f64 * s).abs() < 1e-5 * (1.0 + v.abs() as f64));
            assert!((dv as f64 - s * (1.0 + v as f64 * (1.0 - s))).abs() < 1e-5);
        }
    }
}

//! Sensor realism: Kinect-like depth noise growing with the square of distance (about 1.5 mm
//! at 1 m), quantisation to the depth factor, missing depth outside 0.4-6 m, on grazing
//! surfaces and along object boundaries; colour noise.

use rand::{Rng, RngCore};
use rand_chacha::ChaCha8Rng;

pub const DEPTH_FACTOR: f64 = 5000.0;
pub const MIN_DEPTH: f32 = 0.4;
pub const MAX_DEPTH: f32 = 6.0;
/// Standard deviation of the depth noise at 1 m (it grows with z^2).
pub const SIGMA_AT_1M: f32 = 0.0015;
/// Below this |cos| between ray and surface normal, a structured-light sensor returns nothing.
pub const GRAZING_COS: f32 = 0.12;

/// Standard normal quantiles at 4096 evenly spaced probabilities (Box-Muller pairs would cost
/// a log, a square root and a cosine per sample: most of the colour-noise time).
fn normal_table() -> &'static [f32; 4096] {
    static TABLE: std::sync::OnceLock<Box<[f32; 4096]>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        // Invert the normal CDF by bisection, once per process.
        let cdf = |x: f64| 0.5 * (1.0 + erf(x / std::f64::consts::SQRT_2));
        let mut t = Box::new([0f32; 4096]);
        for (k, v) in t.iter_mut().enumerate() {
            let p = (k as f64 + 0.5) / 4096.0;
            let (mut lo, mut hi) = (-8.0f64, 8.0f64);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if cdf(mid) < p {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            *v = (0.5 * (lo + hi)) as f32;
        }
        t
    })
}

/// The error function (Abramowitz & Stegun 7.1.26, |error| < 1.5e-7).
fn erf(x: f64) -> f64 {
    let s = x.signum();
    let x = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let y = 1.0
        - (((((1.061_405_429 * t - 1.453_152_027) * t) + 1.421_413_741) * t - 0.284_496_736) * t + 0.254_829_592)
            * t
            * (-x * x).exp();
    s * y
}

/// A standard normal sample (table lookup: 4096 quantiles).
#[inline]
pub fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    normal_table()[(rng.next_u32() >> 20) as usize]
}

/// Raw 16-bit depth (5000 per metre, 0 = no reading) from exact depth.
pub fn depth_to_raw(depth: &[f32], cos_view: &[f32], width: usize, height: usize, rng: &mut ChaCha8Rng) -> Vec<u16> {
    let mut raw = vec![0u16; depth.len()];
    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            let z = depth[i];
            if !(MIN_DEPTH..=MAX_DEPTH).contains(&z) || cos_view[i] < GRAZING_COS {
                continue;
            }
            // Depth discontinuities: the sensor loses most pixels along object boundaries.
            let neighbours = [
                (x > 0).then(|| depth[i - 1]),
                (x + 1 < width).then(|| depth[i + 1]),
                (y > 0).then(|| depth[i - width]),
                (y + 1 < height).then(|| depth[i + width]),
            ];
            let edge = neighbours
                .iter()
                .flatten()
                .any(|&n| n == 0.0 || (n - z).abs() > 0.05 * z);
            if edge && rng.gen::<f32>() < 0.7 {
                continue;
            }
            let noisy = z + SIGMA_AT_1M * z * z * gaussian(rng);
            raw[i] = (noisy as f64 * DEPTH_FACTOR).round().clamp(1.0, u16::MAX as f64) as u16;
        }
    }
    raw
}

/// Add Gaussian noise of `sigma` grey levels to every channel.
pub fn colour_noise(rgb: &mut [u8], sigma: f32, rng: &mut ChaCha8Rng) {
    let table = normal_table();
    for chunk in rgb.chunks_mut(2) {
        // One 32-bit draw gives two 12-bit quantile indices.
        let r = rng.next_u32();
        for (k, v) in chunk.iter_mut().enumerate() {
            let g = table[((r >> (k * 16)) & 0xFFF) as usize];
            *v = (*v as f32 + sigma * g + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn the_normal_table_is_standard_normal() {
        let t = normal_table();
        let mean = t.iter().map(|&v| v as f64).sum::<f64>() / 4096.0;
        let var = t.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / 4096.0;
        assert!(mean.abs() < 1e-6 && (var.sqrt() - 1.0).abs() < 0.01, "{mean} {var}");
        assert!((t[2048] - 0.0003).abs() < 0.001 && t[0] < -3.0 && t[4095] > 3.0);
    }

    #[test]
    fn depth_noise_grows_with_distance_and_range_is_cut() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = 200 * 200;
        for (z, sigma) in [(1.0f32, 0.0015f32), (3.0, 0.0135)] {
            let raw = depth_to_raw(&vec![z; n], &vec![1.0; n], 200, 200, &mut rng);
            let vals: Vec<f32> = raw.iter().filter(|&&r| r > 0).map(|&r| r as f32 / 5000.0).collect();
            assert!(vals.len() > n * 9 / 10);
            let mean = vals.iter().sum::<f32>() / vals.len() as f32;
            let sd = (vals.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / vals.len() as f32).sqrt();
            assert!((mean - z).abs() < 0.001, "{mean}");
            assert!((sd - sigma).abs() < 0.25 * sigma + 0.0002, "z={z}: sd {sd} vs {sigma}");
        }
        let raw = depth_to_raw(&[0.3, 7.0, 2.0, 2.0], &[1.0, 1.0, 0.05, 1.0], 4, 1, &mut rng);
        assert_eq!(&raw[..3], &[0, 0, 0], "too near, too far, grazing");
    }
}

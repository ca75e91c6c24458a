//! Sensor realism: Kinect-like depth noise growing with the square of distance (about 1.5 mm
//! at 1 m), quantisation to the depth factor, missing depth outside 0.4-6 m, on grazing
//! surfaces and along object boundaries; colour noise.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

pub const DEPTH_FACTOR: f64 = 5000.0;
pub const MIN_DEPTH: f32 = 0.4;
pub const MAX_DEPTH: f32 = 6.0;
/// Standard deviation of the depth noise at 1 m (it grows with z^2).
pub const SIGMA_AT_1M: f32 = 0.0015;
/// Below this |cos| between ray and surface normal, a structured-light sensor returns nothing.
pub const GRAZING_COS: f32 = 0.12;

/// A standard normal sample (Box-Muller).
pub fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f32 = rng.gen::<f32>().max(1e-12);
    let u2: f32 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f32::consts::PI * u2).cos()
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
    for v in rgb.iter_mut() {
        *v = (*v as f32 + sigma * gaussian(rng)).round().clamp(0.0, 255.0) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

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

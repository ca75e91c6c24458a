//! Sensor realism: Kinect-like depth noise growing with the square of distance (about 1.5 mm
//! at 1 m), quantisation to the depth factor, missing depth outside 0.4-6 m, on grazing
//! surfaces and along object boundaries (a share of the pixels beside a depth discontinuity:
//! the suite's 70%, or a real TUM frame's 5%); colour noise. [`DepthModel::Kinect`] makes the depth
//! as a Kinect v1 does, from a disparity quantised to 1/8 pixel, so that far depth comes in
//! steps (7 cm at 5 m) as in TUM RGB-D's recordings.

use rand::{Rng, RngCore};
use rand_chacha::ChaCha8Rng;

pub const DEPTH_FACTOR: f64 = 5000.0;
pub const MIN_DEPTH: f32 = 0.4;
pub const MAX_DEPTH: f32 = 6.0;
/// Standard deviation of the depth noise at 1 m (it grows with z^2).
pub const SIGMA_AT_1M: f32 = 0.0015;
/// Below this |cos| between ray and surface normal, a structured-light sensor returns nothing.
pub const GRAZING_COS: f32 = 0.12;

/// The Kinect v1's infrared focal length (pixels, at 640 columns) and projector-camera
/// baseline (metres): about 580 px and 7.5 cm, the values its calibrations find (Konolige &
/// Mihelich's ROS `kinect_calibration` notes; Khoshelham & Elberink, Sensors 2012).
pub const KINECT_FOCAL_PX: f32 = 580.0;
pub const KINECT_BASELINE_M: f32 = 0.075;
/// The Kinect v1 reports disparity in units of 1/8 pixel (ibid.).
pub const KINECT_DISPARITY_STEPS_PER_PX: f32 = 8.0;
/// The Kinect v1 reads depth farther than the Gaussian model's 6 m: TUM fr3 frames hold depth
/// out to about 9.5 m (../shared's has 9.33 m), where its steps are some 25 cm apart.
pub const KINECT_MAX_DEPTH: f32 = 9.5;
/// The share of pixels beside a depth discontinuity (a 4-neighbour more than 5% nearer or
/// farther, or empty) that read nothing: the suite's value. A real Kinect loses far fewer
/// there: ../shared's TUM fr3 frame reads 96% of the pixels within 2 of a depth edge, which
/// [`TUM_EDGE_DROPOUT`] reproduces (crates/gy-sim/tests/kinect_depth_vs_tum.rs).
pub const DEFAULT_EDGE_DROPOUT: f32 = 0.7;
/// The edge dropout that gives a real TUM fr3 frame's share of readings near depth edges.
pub const TUM_EDGE_DROPOUT: f32 = 0.05;
/// The side (pixels) of the patches over which the Kinect's disparity errors are correlated:
/// its block matching compares windows of about this size, so neighbours share their error.
const KINECT_PATCH_PX: usize = 8;

/// How the simulated sensor turns exact depth into its reading.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DepthModel {
    /// Gaussian noise in depth (sigma 1.5 mm x z^2 in metres), rounded to the depth factor's
    /// 0.2 mm: the benchmark suite's model.
    #[default]
    Gaussian,
    /// Depth from disparity, as a Kinect v1 measures it: the disparity `f b / z` gets noise of
    /// the same size at 1 m as the Gaussian model (so `sigma_z` still grows as 1.5 mm x z^2),
    /// half of its variance independent per pixel and half correlated over 8-pixel patches,
    /// and is quantised to 1/8 pixel before `z = f b / d`. Far depth then comes in steps of
    /// z^2 / (8 f b): 2.9 mm at 1 m, 2.6 cm at 3 m, 7.2 cm at 5 m, 26 cm at 9.5 m, the
    /// farthest it reads ([`KINECT_MAX_DEPTH`]).
    Kinect,
}

/// A smooth standard-normal field: independent values on a grid every [`KINECT_PATCH_PX`]
/// pixels, bilinearly interpolated and scaled so that its variance averaged over a patch is 1.
struct PatchField {
    columns: usize,
    values: Vec<f32>,
}

impl PatchField {
    fn new(width: usize, height: usize, rng: &mut ChaCha8Rng) -> PatchField {
        let (columns, rows) = (width / KINECT_PATCH_PX + 2, height / KINECT_PATCH_PX + 2);
        PatchField {
            columns,
            values: (0..columns * rows).map(|_| gaussian(rng)).collect(),
        }
    }

    fn at(&self, x: usize, y: usize) -> f32 {
        let p = KINECT_PATCH_PX as f32;
        let (gx, gy) = (x as f32 / p, y as f32 / p);
        let (x0, y0) = (gx as usize, gy as usize);
        let (u, v) = (gx - x0 as f32, gy - y0 as f32);
        let g = |i: usize, j: usize| self.values[j * self.columns + i];
        let top = g(x0, y0) * (1.0 - u) + g(x0 + 1, y0) * u;
        let bottom = g(x0, y0 + 1) * (1.0 - u) + g(x0 + 1, y0 + 1) * u;
        // Bilinear weights leave a variance of ((1-u)^2 + u^2)((1-v)^2 + v^2), 4/9 on
        // average over the patch: 1.5 brings the average back to 1.
        1.5 * (top * (1.0 - v) + bottom * v)
    }
}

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

/// Raw 16-bit depth (5000 per metre, 0 = no reading) from exact depth, by `model`; pixels
/// beside a depth discontinuity read nothing with probability `edge_dropout`.
pub fn depth_to_raw(
    depth: &[f32],
    cos_view: &[f32],
    width: usize,
    height: usize,
    model: DepthModel,
    edge_dropout: f32,
    rng: &mut ChaCha8Rng,
) -> Vec<u16> {
    let mut raw = vec![0u16; depth.len()];
    let max_depth = match model {
        DepthModel::Gaussian => MAX_DEPTH,
        DepthModel::Kinect => KINECT_MAX_DEPTH,
    };
    // The disparity of depth z is fb / z pixels; the focal length scales with the image.
    let fb = KINECT_FOCAL_PX * (width as f32 / 640.0) * KINECT_BASELINE_M;
    // sigma_z = z^2 / fb x sigma_d: this sigma_d gives SIGMA_AT_1M x z^2.
    let sigma_d = SIGMA_AT_1M * fb;
    // The field draws from its own stream of the generator, so that every other draw, and the
    // colour noise after them, is the same under both models: a Kinect sequence has the
    // Gaussian one's colour images, and differs from it in depth only.
    let field = (model == DepthModel::Kinect).then(|| {
        let mut own = rng.clone();
        own.set_stream(1);
        PatchField::new(width, height, &mut own)
    });
    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            let z = depth[i];
            if !(MIN_DEPTH..=max_depth).contains(&z) || cos_view[i] < GRAZING_COS {
                continue;
            }
            // Depth discontinuities: the sensor loses pixels along object boundaries. (The draw
            // is made whatever the dropout, so the suite's 0.7 gives its files bit for bit; a
            // dropped pixel draws no noise, so another dropout also moves the noise after it.)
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
            if edge && rng.gen::<f32>() < edge_dropout {
                continue;
            }
            let noisy = match &field {
                None => z + SIGMA_AT_1M * z * z * gaussian(rng),
                Some(field) => {
                    let noise = std::f32::consts::FRAC_1_SQRT_2 * (gaussian(rng) + field.at(x, y));
                    let d = fb / z + sigma_d * noise;
                    let steps = KINECT_DISPARITY_STEPS_PER_PX;
                    let quantised = (d * steps).round() / steps;
                    if quantised <= 0.0 {
                        continue;
                    }
                    fb / quantised
                }
            };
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
            let raw = depth_to_raw(
                &vec![z; n],
                &vec![1.0; n],
                200,
                200,
                DepthModel::Gaussian,
                DEFAULT_EDGE_DROPOUT,
                &mut rng,
            );
            let vals: Vec<f32> = raw.iter().filter(|&&r| r > 0).map(|&r| r as f32 / 5000.0).collect();
            assert!(vals.len() > n * 9 / 10);
            let mean = vals.iter().sum::<f32>() / vals.len() as f32;
            let sd = (vals.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / vals.len() as f32).sqrt();
            assert!((mean - z).abs() < 0.001, "{mean}");
            assert!((sd - sigma).abs() < 0.25 * sigma + 0.0002, "z={z}: sd {sd} vs {sigma}");
        }
        let raw = depth_to_raw(
            &[0.3, 7.0, 2.0, 2.0],
            &[1.0, 1.0, 0.05, 1.0],
            4,
            1,
            DepthModel::Gaussian,
            DEFAULT_EDGE_DROPOUT,
            &mut rng,
        );
        assert_eq!(&raw[..3], &[0, 0, 0], "too near, too far, grazing");
        // The Kinect model reads farther, to 9.5 m (a 640-pixel row: its f b is for that width).
        let mut read = |z: f32, model| {
            depth_to_raw(&[z; 640], &[1.0; 640], 640, 1, model, DEFAULT_EDGE_DROPOUT, &mut rng)[320] > 0
        };
        assert!(read(9.0, DepthModel::Kinect) && !read(9.0, DepthModel::Gaussian));
        assert!(!read(10.0, DepthModel::Kinect) && !read(0.3, DepthModel::Kinect));
    }

    /// The readings of a flat wall at depth `z` (metres, no reading dropped), and their
    /// errors, row-major over `side` x `side` pixels.
    fn wall(z: f32, side: usize, model: DepthModel, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = side * side;
        let raw = depth_to_raw(
            &vec![z; n],
            &vec![1.0; n],
            side,
            side,
            model,
            DEFAULT_EDGE_DROPOUT,
            &mut rng,
        );
        assert!(raw.iter().all(|&r| r > 0), "a frontal wall at {z} m is read everywhere");
        raw.iter().map(|&r| r as f32 / 5000.0).collect()
    }

    #[test]
    fn kinect_depth_comes_in_disparity_steps_with_the_gaussian_models_spread() {
        // f b at 640 columns, the walls' width below.
        let fb = KINECT_FOCAL_PX * KINECT_BASELINE_M;
        for z in [1.0f32, 3.0, 5.0] {
            let vals = wall(z, 640, DepthModel::Kinect, 7);
            // Every reading is fb / (k / 8) for an integer k, up to the 0.2 mm of the raw units.
            for &v in vals.iter().step_by(97) {
                let k = 8.0 * fb / v;
                assert!(
                    (fb / (k.round() / 8.0) - v).abs() <= 0.000_11,
                    "z={z}: {v} m is not on a step"
                );
            }
            let mut distinct: Vec<u32> = vals.iter().map(|v| (v * 5000.0).round() as u32).collect();
            distinct.sort_unstable();
            distinct.dedup();
            let step = z * z / (8.0 * fb);
            if z >= 3.0 {
                // Far: a handful of depth planes about z^2 / (8 fb) apart (7.2 cm at 5 m).
                let gaps: Vec<f32> = distinct.windows(2).map(|w| (w[1] - w[0]) as f32 / 5000.0).collect();
                let middle = gaps[gaps.len() / 2];
                assert!((middle - step).abs() < 0.1 * step, "z={z}: steps {middle} vs {step}");
                assert!(distinct.len() < 16, "z={z}: {} planes", distinct.len());
            }
            let mean = vals.iter().sum::<f32>() / vals.len() as f32;
            let sd = (vals.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / vals.len() as f32).sqrt();
            // The same noise as the Gaussian model, plus the quantisation's (step^2 / 12).
            let sigma = SIGMA_AT_1M * z * z;
            let want = (sigma * sigma + step * step / 12.0).sqrt();
            assert!((sd - want).abs() < 0.2 * want, "z={z}: sd {sd} vs {want}");
            assert!((mean - z).abs() < 0.25 * sigma, "z={z}: mean {mean}");
        }
    }

    #[test]
    fn kinect_errors_are_shared_by_neighbours_and_gaussian_ones_are_not() {
        // Correlation of the errors of horizontally adjacent pixels, at 2 m. Half the
        // disparity noise's variance is shared by neighbours; the 1/8-pixel rounding (twice the
        // noise's sigma, at every depth) adds its own error and leaves about 0.2 of it.
        let neighbour_correlation = |model| {
            let side = 320;
            let e: Vec<f32> = wall(2.0, side, model, 3).iter().map(|v| v - 2.0).collect();
            let pairs = e.chunks(side).flat_map(|row| row.windows(2).map(|w| (w[0], w[1])));
            let (mut ab, mut aa) = (0.0f64, 0.0f64);
            for (a, b) in pairs {
                ab += (a * b) as f64;
                aa += (a * a) as f64;
            }
            ab / aa
        };
        let kinect = neighbour_correlation(DepthModel::Kinect);
        let gaussian = neighbour_correlation(DepthModel::Gaussian);
        assert!(kinect > 0.15, "kinect: {kinect}");
        assert!(gaussian.abs() < 0.03, "gaussian: {gaussian}");
    }
}

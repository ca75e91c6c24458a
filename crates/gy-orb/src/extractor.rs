//! The ORB extractor: ORB-SLAM's `ORBextractor::operator()` (ComputePyramid,
//! ComputeKeyPointsOctTree, orientation, smoothing, description), without its OpenCV calls.

use crate::blur::gaussian_7x7;
use crate::fast::{detect, Corner, FastScratch};
use crate::harris::harris_response;
use crate::matcher::Descriptor;
use crate::orientation::{circular_patch_extents, ic_angle};
use crate::pattern::BIT_PATTERN_31;
use crate::quadtree::{distribute, Candidate};
use crate::{pyramid, FeatureMask, GrayImage, OrbError, EDGE_THRESHOLD, HALF_PATCH_SIZE, PATCH_SIZE};
use rayon::prelude::*;

/// Default [`OrbParams::pool_factor`] (measured in docs/BENCHMARKS.md).
pub const DEFAULT_POOL_FACTOR: f32 = 1.0;

/// Cell size for FAST (ORB-SLAM2's `W`).
const CELL: f32 = 30.0;

/// How corners are ranked when the quadtree keeps the strongest one per node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Response {
    /// ORB-SLAM's choice: the FAST score.
    Fast,
    /// OpenCV ORB's choice: the Harris response (more repeatable; the default here, measured
    /// in docs/BENCHMARKS.md).
    #[default]
    Harris,
}

/// ORB-SLAM's `ORBextractor.*` settings, and the corner ranking.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbParams {
    pub n_features: usize,
    pub scale_factor: f32,
    pub n_levels: usize,
    pub ini_th_fast: u8,
    pub min_th_fast: u8,
    pub response: Response,
    /// `None`: ORB-SLAM exactly, every corner goes to the quadtree. `Some(f)`: only the best
    /// `f x budget` corners by response do (after OpenCV's 2 x budget FAST pre-selection), which
    /// makes the selection far more repeatable between views (docs/BENCHMARKS.md).
    pub pool_factor: Option<f32>,
}

impl OrbParams {
    /// ORB-SLAM's extractor exactly: FAST-score ranking, all corners to the quadtree.
    pub fn orb_slam(self) -> Self {
        OrbParams {
            response: Response::Fast,
            pool_factor: None,
            ..self
        }
    }
}

impl Default for OrbParams {
    fn default() -> Self {
        Self::from(&gy_io::OrbExtractorSettings::default())
    }
}

impl From<&gy_io::OrbExtractorSettings> for OrbParams {
    fn from(s: &gy_io::OrbExtractorSettings) -> Self {
        OrbParams {
            n_features: s.n_features as usize,
            scale_factor: s.scale_factor as f32,
            n_levels: s.n_levels as usize,
            ini_th_fast: s.ini_th_fast.min(255) as u8,
            min_th_fast: s.min_th_fast.min(255) as u8,
            response: Response::default(),
            pool_factor: Some(DEFAULT_POOL_FACTOR),
        }
    }
}

/// A keypoint in full-resolution (level 0) pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeyPoint {
    pub x: f32,
    pub y: f32,
    /// Pyramid level (octave).
    pub level: u8,
    /// Orientation in degrees, `[0, 360)`, image axes (x right, y down).
    pub angle: f32,
    /// Corner strength used for selection (Harris response or FAST score, see [`Response`]).
    pub response: f32,
    /// Diameter of the described patch at full resolution: 31 x scale^level.
    pub size: f32,
}

/// Keypoints and their descriptors (same order).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Features {
    pub keypoints: Vec<KeyPoint>,
    pub descriptors: Vec<Descriptor>,
}

#[derive(Debug, Clone)]
pub struct OrbExtractor {
    params: OrbParams,
    scale: Vec<f32>,
    inv_scale: Vec<f32>,
    features_per_level: Vec<usize>,
    umax: [i32; HALF_PATCH_SIZE + 1],
    pattern_x: [f32; 512],
    pattern_y: [f32; 512],
}

/// `cvRound` (round half to even) for |v| < 2^22, without SSE4.1's `roundss`.
#[inline(always)]
fn round_even(v: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23
    ((v + MAGIC).to_bits() as i32) - 0x4B40_0000
}

/// ORB-SLAM's split of `n_features` over the levels, in geometric proportion:
/// n (1 - f) / (1 - f^L) f^k with f = 1 / scale, rounded, the rest on the top level.
fn level_budgets(n_features: usize, scale_factor: f32, n_levels: usize) -> Vec<usize> {
    let factor = 1.0 / scale_factor;
    let mut desired = n_features as f32 * (1.0 - factor) / (1.0 - factor.powi(n_levels as i32));
    let mut budgets = vec![0usize; n_levels];
    let mut sum = 0usize;
    for f in budgets.iter_mut().take(n_levels - 1) {
        *f = round_even(desired).max(0) as usize;
        sum += *f;
        desired *= factor;
    }
    budgets[n_levels - 1] = n_features.saturating_sub(sum);
    budgets
}

impl OrbExtractor {
    pub fn new(params: OrbParams) -> Result<Self, OrbError> {
        if params.n_levels == 0 || params.n_levels > 32 {
            return Err(OrbError::InvalidParams(format!(
                "nLevels must be 1..=32, got {}",
                params.n_levels
            )));
        }
        if !(params.scale_factor > 1.0 && params.scale_factor.is_finite()) {
            return Err(OrbError::InvalidParams(format!(
                "scaleFactor must be > 1, got {}",
                params.scale_factor
            )));
        }
        if params.min_th_fast == 0 || params.ini_th_fast == 0 {
            return Err(OrbError::InvalidParams("FAST thresholds must be positive".into()));
        }
        let mut scale = vec![1.0f32; params.n_levels];
        for k in 1..params.n_levels {
            scale[k] = scale[k - 1] * params.scale_factor;
        }
        let inv_scale: Vec<f32> = scale.iter().map(|s| 1.0 / s).collect();
        let features_per_level = level_budgets(params.n_features, params.scale_factor, params.n_levels);
        let mut pattern_x = [0f32; 512];
        let mut pattern_y = [0f32; 512];
        for (i, p) in BIT_PATTERN_31.iter().enumerate() {
            pattern_x[2 * i] = p[0] as f32;
            pattern_y[2 * i] = p[1] as f32;
            pattern_x[2 * i + 1] = p[2] as f32;
            pattern_y[2 * i + 1] = p[3] as f32;
        }
        Ok(OrbExtractor {
            params,
            scale,
            inv_scale,
            features_per_level,
            umax: circular_patch_extents(),
            pattern_x,
            pattern_y,
        })
    }

    pub fn params(&self) -> &OrbParams {
        &self.params
    }

    /// Scale factor of each level (`scale^k`).
    pub fn scale_factors(&self) -> &[f32] {
        &self.scale
    }

    /// Feature budget of each level.
    pub fn features_per_level(&self) -> &[usize] {
        &self.features_per_level
    }

    /// Smallest width/height an image needs for this pyramid: the top level must hold one cell
    /// plus the borders.
    pub fn min_image_size(&self) -> usize {
        let top = 2 * EDGE_THRESHOLD + 8;
        (top as f32 * self.scale[self.params.n_levels - 1]).ceil() as usize
    }

    fn check_size(&self, image: &GrayImage) -> Result<(), OrbError> {
        if image.width == 0 || image.height == 0 {
            return Err(OrbError::Empty);
        }
        let sizes = pyramid::level_sizes(image.width, image.height, &self.inv_scale);
        let (top_w, top_h) = sizes[sizes.len() - 1];
        let min = 2 * EDGE_THRESHOLD + 8;
        if top_w < min || top_h < min {
            return Err(OrbError::TooSmall {
                width: image.width,
                height: image.height,
                levels: self.params.n_levels,
                scale: self.params.scale_factor,
                top_w,
                top_h,
                min,
            });
        }
        Ok(())
    }

    /// Extract features; no feature is detected where `mask` is set. `threads > 1` spreads the
    /// pyramid levels over that many threads (same result as one thread).
    pub fn extract(&self, image: &GrayImage, mask: Option<&FeatureMask>, threads: usize) -> Result<Features, OrbError> {
        self.extract_levels(image, mask, &self.features_per_level, threads)
    }

    /// As [`OrbExtractor::extract`], with `n_features` in place of the settings' budget for
    /// this image (split over the levels the same way). A caller that masks part of an image
    /// uses it to keep the features' density over what is open, rather than their count.
    pub fn extract_with_budget(
        &self,
        image: &GrayImage,
        mask: Option<&FeatureMask>,
        n_features: usize,
        threads: usize,
    ) -> Result<Features, OrbError> {
        if n_features == self.params.n_features {
            return self.extract(image, mask, threads);
        }
        let budgets = level_budgets(n_features, self.params.scale_factor, self.params.n_levels);
        self.extract_levels(image, mask, &budgets, threads)
    }

    fn extract_levels(
        &self,
        image: &GrayImage,
        mask: Option<&FeatureMask>,
        budgets: &[usize],
        threads: usize,
    ) -> Result<Features, OrbError> {
        self.check_size(image)?;
        if let Some(m) = mask {
            if (m.width, m.height) != (image.width, image.height) {
                return Err(OrbError::MaskSize {
                    mask_w: m.width,
                    mask_h: m.height,
                    width: image.width,
                    height: image.height,
                });
            }
        }
        let upper = pyramid::build(image, &self.inv_scale);
        let levels: Vec<&GrayImage> = std::iter::once(image).chain(upper.iter()).collect();
        let per_level: Vec<Features> = if threads > 1 {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .map_err(|e| OrbError::InvalidParams(e.to_string()))?;
            pool.install(|| {
                levels
                    .par_iter()
                    .enumerate()
                    .map(|(k, img)| self.extract_level(k, img, mask, budgets[k]))
                    .collect()
            })
        } else {
            levels
                .iter()
                .enumerate()
                .map(|(k, img)| self.extract_level(k, img, mask, budgets[k]))
                .collect()
        };
        for level in upper {
            level.recycle();
        }
        let mut out = Features::default();
        for f in per_level {
            out.keypoints.extend(f.keypoints);
            out.descriptors.extend(f.descriptors);
        }
        Ok(out)
    }

    /// Detection, distribution, orientation and description on one level (compiled for AVX2
    /// too, chosen at run time: the orientation, Harris and descriptor loops inline into it).
    fn extract_level(&self, level: usize, img: &GrayImage, mask: Option<&FeatureMask>, budget: usize) -> Features {
        crate::simd_dispatch!(extract_level_impl(self, level, img, mask, budget))
    }
}

#[inline(always)]
fn extract_level_impl(
    ex: &OrbExtractor,
    level: usize,
    img: &GrayImage,
    mask: Option<&FeatureMask>,
    budget: usize,
) -> Features {
    ex.extract_level_body(level, img, mask, budget)
}

impl OrbExtractor {
    #[inline(always)]
    fn extract_level_body(&self, level: usize, img: &GrayImage, mask: Option<&FeatureMask>, budget: usize) -> Features {
        let scale = self.scale[level];
        let allowed = |c: &Corner| mask.is_none_or(|m| !m.forbidden(c.x as f32 * scale, c.y as f32 * scale));
        let min_border = (EDGE_THRESHOLD - 3) as i32;
        let max_x = img.width as i32 - min_border;
        let max_y = img.height as i32 - min_border;
        let (width, height) = (max_x - min_border, max_y - min_border);
        let n_cols = ((width as f32 / CELL) as i32).max(1);
        let n_rows = ((height as f32 / CELL) as i32).max(1);
        let w_cell = (width as f32 / n_cols as f32).ceil() as i32;
        let h_cell = (height as f32 / n_rows as f32).ceil() as i32;

        // FAST over the whole detection area at the initial threshold.
        let mut scratch = FastScratch::default();
        let (dx0, dy0) = ((min_border + 3) as usize, (min_border + 3) as usize);
        let (dx1, dy1) = ((max_x - 3) as usize, (max_y - 3) as usize);
        let mut corners = Vec::with_capacity(4096);
        detect(
            img,
            dx0,
            dy0,
            dx1,
            dy1,
            self.params.ini_th_fast,
            &mut scratch,
            &mut corners,
        );
        corners.retain(|c| allowed(c));

        // Cells without a corner retry at the fallback threshold.
        let cell_of = |c: &Corner| {
            let i = ((c.y as i32 - min_border - 3) / h_cell).clamp(0, n_rows - 1);
            let j = ((c.x as i32 - min_border - 3) / w_cell).clamp(0, n_cols - 1);
            (i * n_cols + j) as usize
        };
        let mut occupied = vec![false; (n_rows * n_cols) as usize];
        for c in &corners {
            occupied[cell_of(c)] = true;
        }
        // ORB-SLAM retries every empty cell at the lower threshold, so that low-contrast areas
        // keep some features. With a pool (ranking by response, as OpenCV), the retry only runs
        // where the level is short of corners: when the initial threshold already found its
        // budget, the weak retry corners would hardly enter the pool, and on low-texture
        // images the retry costs a fifth of the extraction time.
        let fallback_matters = self.params.pool_factor.is_none() || corners.len() < budget;
        if self.params.min_th_fast < self.params.ini_th_fast && fallback_matters {
            // Runs of neighbouring empty cells in a cell row are searched as one rectangle:
            // fewer, longer rows for the vector code. Suppression then also works across the
            // cells of a run, where ORB-SLAM suppresses within each cell.
            let mut extra = Vec::new();
            for i in 0..n_rows {
                let mut j = 0;
                while j < n_cols {
                    if occupied[(i * n_cols + j) as usize] {
                        j += 1;
                        continue;
                    }
                    let first = j;
                    while j < n_cols && !occupied[(i * n_cols + j) as usize] {
                        j += 1;
                    }
                    let x0 = min_border + first * w_cell + 3;
                    let y0 = min_border + i * h_cell + 3;
                    let x1 = (min_border + j * w_cell + 3).min(max_x - 3);
                    let y1 = (y0 + h_cell).min(max_y - 3);
                    if x0 < x1 && y0 < y1 {
                        detect(
                            img,
                            x0 as usize,
                            y0 as usize,
                            x1 as usize,
                            y1 as usize,
                            self.params.min_th_fast,
                            &mut scratch,
                            &mut extra,
                        );
                    }
                }
            }
            extra.retain(|c| allowed(c));
            corners.extend(extra);
        }

        let to_candidate = |c: &Corner, response: f32| Candidate {
            x: (c.x as i32 - min_border) as f32,
            y: (c.y as i32 - min_border) as f32,
            response,
        };
        // `pool[i]` indexes `corners`; `cands[i]` is its quadtree candidate.
        let (pool, cands): (Vec<usize>, Vec<Candidate>) = match self.params.pool_factor {
            None => (0..corners.len())
                .map(|i| {
                    let c = &corners[i];
                    let r = match self.params.response {
                        Response::Fast => c.score as f32,
                        Response::Harris => harris_response(img, c.x as usize, c.y as usize),
                    };
                    (i, to_candidate(c, r))
                })
                .unzip(),
            Some(f) => {
                // OpenCV's pre-selection: the 2N best FAST scores, ranked by the response,
                // the best f * N of them go to the quadtree.
                let mut idx: Vec<usize> = (0..corners.len()).collect();
                idx.sort_by_key(|&i| (std::cmp::Reverse(corners[i].score), corners[i].y, corners[i].x));
                idx.truncate(2 * budget);
                let mut ranked: Vec<(usize, f32)> = Vec::with_capacity(idx.len());
                for i in idx {
                    let c = &corners[i];
                    let r = match self.params.response {
                        Response::Fast => c.score as f32,
                        Response::Harris => harris_response(img, c.x as usize, c.y as usize),
                    };
                    ranked.push((i, r));
                }
                ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
                ranked.truncate((budget as f32 * f).ceil() as usize);
                ranked
                    .into_iter()
                    .map(|(i, r)| (i, to_candidate(&corners[i], r)))
                    .unzip()
            }
        };
        let mut kept = distribute(&cands, width, height, budget);
        if self.params.pool_factor.is_some() && kept.len() > budget {
            kept.sort_by(|&a, &b| cands[b].response.total_cmp(&cands[a].response).then(a.cmp(&b)));
            kept.truncate(budget);
        }

        let size = PATCH_SIZE as f32 * scale;
        // Plain loops rather than iterator closures from here on: closures are compiled outside
        // the AVX2 copy of this function and lose its vector code.
        let mut keypoints: Vec<KeyPoint> = Vec::with_capacity(kept.len());
        for &k in &kept {
            let c = &corners[pool[k]];
            keypoints.push(KeyPoint {
                x: c.x as f32,
                y: c.y as f32,
                level: level as u8,
                angle: ic_angle(img, c.x as usize, c.y as usize, &self.umax),
                response: cands[k].response,
                size,
            });
        }
        // Deterministic order: row-major within the level.
        keypoints.sort_by(|a, b| (a.y, a.x).partial_cmp(&(b.y, b.x)).unwrap_or(std::cmp::Ordering::Equal));

        let descriptors = if keypoints.is_empty() {
            Vec::new()
        } else {
            let blurred = gaussian_7x7(img);
            let mut d = Vec::with_capacity(keypoints.len());
            for kp in &keypoints {
                d.push(self.describe(&blurred, kp));
            }
            blurred.recycle();
            d
        };
        for kp in &mut keypoints {
            kp.x *= scale;
            kp.y *= scale;
        }
        Features { keypoints, descriptors }
    }

    /// Steered BRIEF on the smoothed level image, rounding the rotated pattern as ORB-SLAM does.
    #[inline(always)]
    fn describe(&self, img: &GrayImage, kp: &KeyPoint) -> Descriptor {
        let angle = kp.angle.to_radians();
        let (a, b) = (angle.cos(), angle.sin());
        let step = img.width as i32;
        let center = (round_even(kp.y) * step + round_even(kp.x)) as isize;
        let mut offsets = [0i32; 512];
        for ((o, &px), &py) in offsets.iter_mut().zip(&self.pattern_x).zip(&self.pattern_y) {
            *o = round_even(px * b + py * a) * step + round_even(px * a - py * b);
        }
        let d = &img.data;
        let mut desc = [0u8; 32];
        for (byte, out) in desc.iter_mut().enumerate() {
            let mut v = 0u8;
            for bit in 0..8 {
                let t = byte * 8 + bit;
                let p = d[(center + offsets[2 * t] as isize) as usize];
                let q = d[(center + offsets[2 * t + 1] as isize) as usize];
                v |= ((p < q) as u8) << bit;
            }
            *out = v;
        }
        desc
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_budgets_follow_orbslam() {
        let e = OrbExtractor::new(OrbParams::default()).unwrap();
        // ORB-SLAM with 1000 features, 1.2, 8 levels.
        assert_eq!(e.features_per_level(), &[217, 181, 151, 126, 105, 87, 73, 60]);
        assert_eq!(e.features_per_level().iter().sum::<usize>(), 1000);
    }

    #[test]
    fn round_even_is_cv_round() {
        for &(v, r) in &[
            (0.5f32, 0),
            (1.5, 2),
            (2.5, 2),
            (-0.5, 0),
            (-1.5, -2),
            (3.49, 3),
            (-7.51, -8),
            (12.0, 12),
        ] {
            assert_eq!(round_even(v), r, "{v}");
        }
    }

    #[test]
    fn bad_parameters_and_sizes_are_errors() {
        assert!(OrbExtractor::new(OrbParams {
            scale_factor: 1.0,
            ..Default::default()
        })
        .is_err());
        assert!(OrbExtractor::new(OrbParams {
            n_levels: 0,
            ..Default::default()
        })
        .is_err());
        let e = OrbExtractor::new(OrbParams::default()).unwrap();
        let small = GrayImage::new(100, 100);
        let err = e.extract(&small, None, 1).unwrap_err();
        assert!(matches!(err, OrbError::TooSmall { .. }), "{err}");
        assert!(err.to_string().contains("at least 46x46"), "{err}");
        assert_eq!(e.extract(&GrayImage::new(0, 0), None, 1).unwrap_err(), OrbError::Empty);
        let mask = FeatureMask::new(10, 10);
        assert!(matches!(
            e.extract(&GrayImage::new(640, 480), Some(&mask), 1),
            Err(OrbError::MaskSize { .. })
        ));
    }

    #[test]
    fn a_budget_per_image_splits_like_the_settings_and_changes_only_the_count() {
        let e = OrbExtractor::new(OrbParams::default()).unwrap();
        let img = crate::gray::noise_image(640, 480, 7);
        let mut mask = FeatureMask::new(640, 480);
        mask.forbid_box(200.0, 100.0, 440.0, 380.0);
        let base = e.extract(&img, Some(&mask), 1).unwrap();
        // The settings' own budget is the plain extraction, bit for bit.
        let same = e.extract_with_budget(&img, Some(&mask), 1000, 1).unwrap();
        assert_eq!(base.keypoints, same.keypoints);
        assert_eq!(base.descriptors, same.descriptors);
        // A larger budget gives more features and never one where the mask forbids them.
        let more = e.extract_with_budget(&img, Some(&mask), 1500, 1).unwrap();
        assert!(
            more.keypoints.len() > base.keypoints.len() + 300,
            "{} vs {}",
            more.keypoints.len(),
            base.keypoints.len()
        );
        assert!(more.keypoints.iter().all(|k| !mask.forbidden(k.x, k.y)));
        assert_eq!(level_budgets(1500, 1.2, 8).iter().sum::<usize>(), 1500);
    }
}

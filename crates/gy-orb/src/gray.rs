//! 8-bit grey images (row-major, stride = width) and masks.

use crate::OrbError;
use image::DynamicImage;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GrayImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl GrayImage {
    pub fn new(width: usize, height: usize) -> Self {
        GrayImage {
            width,
            height,
            data: vec![0; width * height],
        }
    }

    /// An image from this thread's buffer pool, contents unspecified: for outputs that are
    /// written in full. Hand it back with [`GrayImage::recycle`].
    pub(crate) fn pooled(width: usize, height: usize) -> Self {
        GrayImage {
            width,
            height,
            data: crate::buffers::take(width * height),
        }
    }

    /// Return the buffer to this thread's pool.
    pub(crate) fn recycle(self) {
        crate::buffers::give(self.data);
    }

    pub fn from_raw(width: usize, height: usize, data: Vec<u8>) -> Self {
        assert_eq!(data.len(), width * height, "buffer matches dimensions");
        GrayImage { width, height, data }
    }

    #[inline]
    pub fn get(&self, x: usize, y: usize) -> u8 {
        self.data[y * self.width + x]
    }

    #[inline]
    pub fn row(&self, y: usize) -> &[u8] {
        &self.data[y * self.width..(y + 1) * self.width]
    }

    /// Convert any decoded image: grey as is, colour with OpenCV's `RGB2GRAY` weights
    /// (0.299 R + 0.587 G + 0.114 B in 14-bit fixed point), alpha dropped. 16-bit images are
    /// refused: they are depth maps far more often than photographs.
    pub fn from_dynamic(img: &DynamicImage) -> Result<Self, OrbError> {
        let (w, h) = (img.width() as usize, img.height() as usize);
        if w == 0 || h == 0 {
            return Err(OrbError::Empty);
        }
        let data = match img {
            DynamicImage::ImageLuma8(g) => g.as_raw().clone(),
            DynamicImage::ImageLumaA8(g) => g.as_raw().chunks_exact(2).map(|p| p[0]).collect(),
            DynamicImage::ImageRgb8(c) => c.as_raw().chunks_exact(3).map(|p| luma(p[0], p[1], p[2])).collect(),
            DynamicImage::ImageRgba8(c) => c.as_raw().chunks_exact(4).map(|p| luma(p[0], p[1], p[2])).collect(),
            other => {
                return Err(OrbError::UnsupportedDepth(
                    other.color().bits_per_pixel() as u32 / other.color().channel_count() as u32,
                ))
            }
        };
        Ok(GrayImage {
            width: w,
            height: h,
            data,
        })
    }
}

/// Seeded uniform byte noise, for the crate's tests.
#[cfg(test)]
pub(crate) fn noise_image(w: usize, h: usize, seed: u64) -> GrayImage {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let data = (0..w * h).map(|_| rng.gen::<u8>()).collect();
    GrayImage::from_raw(w, h, data)
}

#[inline]
fn luma(r: u8, g: u8, b: u8) -> u8 {
    ((r as u32 * 4899 + g as u32 * 9617 + b as u32 * 1868 + (1 << 13)) >> 14) as u8
}

/// Pixels where no feature may be detected (non-zero = forbidden), in full-resolution image
/// coordinates. The semantic filter masks dynamic objects with it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FeatureMask {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl FeatureMask {
    pub fn new(width: usize, height: usize) -> Self {
        FeatureMask {
            width,
            height,
            data: vec![0; width * height],
        }
    }

    /// Forbid the axis-aligned box `[x0, x1) x [y0, y1)` (clipped to the image).
    pub fn forbid_box(&mut self, x0: f32, y0: f32, x1: f32, y1: f32) {
        let cx = |v: f32| (v.max(0.0) as usize).min(self.width);
        let cy = |v: f32| (v.max(0.0) as usize).min(self.height);
        let (xa, xb, ya, yb) = (cx(x0.floor()), cx(x1.ceil()), cy(y0.floor()), cy(y1.ceil()));
        for y in ya..yb {
            self.data[y * self.width + xa..y * self.width + xb].fill(1);
        }
    }

    #[inline]
    pub fn forbidden(&self, x: f32, y: f32) -> bool {
        let (xi, yi) = (x.round() as isize, y.round() as isize);
        if xi < 0 || yi < 0 || xi as usize >= self.width || yi as usize >= self.height {
            return false;
        }
        self.data[yi as usize * self.width + xi as usize] != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_converts_like_opencv() {
        let img = DynamicImage::ImageRgb8(image::RgbImage::from_raw(2, 1, vec![255, 0, 0, 10, 200, 30]).unwrap());
        let g = GrayImage::from_dynamic(&img).unwrap();
        // cv2.cvtColor(..., COLOR_RGB2GRAY): 76 and 124
        assert_eq!(g.data, vec![76, 124]);
    }

    #[test]
    fn sixteen_bit_and_empty_images_are_refused() {
        let d = DynamicImage::ImageLuma16(image::ImageBuffer::new(4, 4));
        assert_eq!(GrayImage::from_dynamic(&d), Err(OrbError::UnsupportedDepth(16)));
        let e = DynamicImage::ImageLuma8(image::GrayImage::new(0, 0));
        assert_eq!(GrayImage::from_dynamic(&e), Err(OrbError::Empty));
    }

    #[test]
    fn mask_boxes_are_clipped() {
        let mut m = FeatureMask::new(10, 10);
        m.forbid_box(-5.0, 8.2, 3.0, 20.0);
        assert!(m.forbidden(0.0, 9.0) && m.forbidden(2.0, 8.0));
        assert!(!m.forbidden(3.0, 9.0) && !m.forbidden(0.0, 7.0) && !m.forbidden(-1.0, 9.0));
    }
}

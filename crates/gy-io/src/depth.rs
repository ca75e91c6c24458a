//! 16-bit depth images as the TUM RGB-D benchmark stores them: one `u16` per pixel, `0` = no
//! reading, metric depth = value / factor (5000 for TUM, i.e. 0.2 mm steps).

use crate::{IoError, Result};
use image::{DynamicImage, ImageBuffer, Luma};
use std::path::Path;

/// TUM's depth factor: 5000 units per metre.
pub const TUM_DEPTH_FACTOR: f64 = 5000.0;

#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    /// Row-major raw values.
    pub data: Vec<u16>,
    /// Raw units per metre.
    pub factor: f64,
}

impl DepthImage {
    /// A depth image of zeros (no readings).
    pub fn new(width: u32, height: u32, factor: f64) -> Self {
        DepthImage {
            width,
            height,
            data: vec![0; width as usize * height as usize],
            factor,
        }
    }

    /// Load a 16-bit single-channel PNG. 8-bit or colour images are rejected: reading them as
    /// depth would give plausible-looking nonsense.
    pub fn load(path: impl AsRef<Path>, factor: f64) -> Result<Self> {
        let path = path.as_ref();
        let img = image::open(path).map_err(|source| IoError::Image {
            path: path.to_path_buf(),
            source,
        })?;
        match img {
            DynamicImage::ImageLuma16(buf) => Ok(DepthImage {
                width: buf.width(),
                height: buf.height(),
                data: buf.into_raw(),
                factor,
            }),
            other => Err(IoError::invalid(
                path,
                format!("depth image must be 16-bit single-channel, found {:?}", other.color()),
            )),
        }
    }

    /// Save as a 16-bit PNG.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let buf: ImageBuffer<Luma<u16>, &[u16]> = ImageBuffer::from_raw(self.width, self.height, self.data.as_slice())
            .ok_or_else(|| IoError::invalid(path, "depth buffer size does not match its dimensions"))?;
        buf.save_with_format(path, image::ImageFormat::Png)
            .map_err(|source| IoError::Image {
                path: path.to_path_buf(),
                source,
            })
    }

    /// Raw value at `(x, y)`.
    pub fn raw(&self, x: u32, y: u32) -> u16 {
        self.data[y as usize * self.width as usize + x as usize]
    }

    /// Metric depth at `(x, y)`, `None` where there is no reading.
    pub fn metres(&self, x: u32, y: u32) -> Option<f64> {
        match self.raw(x, y) {
            0 => None,
            v => Some(v as f64 / self.factor),
        }
    }

    /// The whole image in metres, `0.0` where there is no reading.
    pub fn to_metres(&self) -> Vec<f32> {
        let scale = 1.0 / self.factor;
        self.data.iter().map(|&v| (v as f64 * scale) as f32).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip_keeps_every_bit() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.png");
        let mut d = DepthImage::new(7, 5, TUM_DEPTH_FACTOR);
        for (i, v) in d.data.iter_mut().enumerate() {
            *v = (i as u16).wrapping_mul(2477);
        }
        d.save_png(&path).unwrap();
        let back = DepthImage::load(&path, TUM_DEPTH_FACTOR).unwrap();
        assert_eq!(back, d);
        assert_eq!(back.metres(0, 0), None);
        assert_eq!(back.metres(1, 0), Some(2477.0 / 5000.0));
    }

    #[test]
    fn eight_bit_images_are_not_depth() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("g.png");
        image::GrayImage::new(4, 4).save(&path).unwrap();
        let err = DepthImage::load(&path, 5000.0).unwrap_err().to_string();
        assert!(
            err.contains("g.png: depth image must be 16-bit single-channel"),
            "{err}"
        );
    }
}

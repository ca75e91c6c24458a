//! Top-down PNG previews for people who just want to look: the occupancy grid with the
//! keyframe path, and the coloured cloud seen from above (below a height cut, so a ceiling
//! does not hide the room).

use std::path::Path;

use image::{Rgb, RgbImage};

use crate::cloud::PointCloud;
use crate::error::{DenseError, Result};
use crate::floor::{FloorFrame, Vec3};
use crate::grid::{OccupancyGrid, FREE, OCCUPIED};

/// Previews are at most this many pixels on their longer side.
const MAX_SIDE: usize = 1600;
/// The cloud preview aims at this many pixels on its longer side.
const TOP_SIDE: usize = 1000;

/// The grid, each cell a square of pixels (north up: the grid's +y), keyframe centres in blue.
pub fn grid_image(grid: &OccupancyGrid, keyframe_centres: &[[f64; 3]]) -> RgbImage {
    let scale = (MAX_SIDE / grid.width.max(grid.height).max(1)).clamp(1, 8);
    let (w, h) = (grid.width * scale, grid.height * scale);
    let mut img = RgbImage::new(w.max(1) as u32, h.max(1) as u32);
    for row in 0..grid.height {
        for col in 0..grid.width {
            let v = grid.cells[row * grid.width + col];
            let c = match v {
                OCCUPIED => Rgb([20, 20, 20]),
                FREE => Rgb([250, 250, 250]),
                _ => Rgb([170, 170, 175]),
            };
            let top = (grid.height - 1 - row) * scale;
            for dy in 0..scale {
                for dx in 0..scale {
                    img.put_pixel((col * scale + dx) as u32, (top + dy) as u32, c);
                }
            }
        }
    }
    let radius = (scale as i64).max(2);
    for c in keyframe_centres {
        let (x, y) = grid.floor.planar(&Vec3::new(c[0], c[1], c[2]));
        let px = ((x - grid.origin[0]) / grid.resolution * scale as f64) as i64;
        let py = h as i64 - 1 - ((y - grid.origin[1]) / grid.resolution * scale as f64) as i64;
        disc(&mut img, px, py, radius, Rgb([30, 90, 230]));
    }
    img
}

/// The cloud from above in the floor frame: per pixel the colour of the highest point below
/// `max_height` (m above the floor). Each point covers a square of `point_size` metres (the
/// cloud's voxel leaf, so surfaces look closed); the image is about 1000 pixels on its longer
/// side (no finer than 5 mm a pixel).
pub fn cloud_top_image(cloud: &PointCloud, floor: &FloorFrame, max_height: f64, point_size: f64) -> RgbImage {
    let projected: Vec<(f64, f64, f64, usize)> = cloud
        .points
        .iter()
        .enumerate()
        .filter(|(_, p)| p.iter().all(|v| v.is_finite()))
        .filter_map(|(i, p)| {
            let v = Vec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let h = floor.height(&v);
            let (x, y) = floor.planar(&v);
            (h <= max_height).then_some((x, y, h, i))
        })
        .collect();
    if projected.is_empty() {
        return RgbImage::from_pixel(1, 1, Rgb([40, 40, 40]));
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for &(x, y, ..) in &projected {
        lo = [lo[0].min(x), lo[1].min(y)];
        hi = [hi[0].max(x), hi[1].max(y)];
    }
    let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let pixel = (extent / TOP_SIDE as f64)
        .clamp(0.005, f64::MAX)
        .max(extent / MAX_SIDE as f64);
    let half = ((point_size / pixel / 2.0).floor() as i64).max(0);
    let w = ((hi[0] - lo[0]) / pixel) as usize + 1;
    let h = ((hi[1] - lo[1]) / pixel) as usize + 1;
    let mut img = RgbImage::from_pixel(w as u32, h as u32, Rgb([40, 40, 40]));
    let mut top = vec![f64::NEG_INFINITY; w * h];
    for (x, y, height, i) in projected {
        let col = ((x - lo[0]) / pixel) as i64;
        let row = (h - 1) as i64 - ((y - lo[1]) / pixel) as i64;
        for r in row - half..=row + half {
            for c in col - half..=col + half {
                if r < 0 || c < 0 || r >= h as i64 || c >= w as i64 {
                    continue;
                }
                let k = r as usize * w + c as usize;
                if height > top[k] {
                    top[k] = height;
                    img.put_pixel(c as u32, r as u32, Rgb(cloud.color(i)));
                }
            }
        }
    }
    img
}

pub fn write_png(img: &RgbImage, path: &Path) -> Result<()> {
    img.save(path).map_err(|e| match e {
        image::ImageError::IoError(io) => DenseError::write(path, io),
        other => DenseError::write(path, std::io::Error::other(other.to_string())),
    })
}

fn disc(img: &mut RgbImage, cx: i64, cy: i64, r: i64, c: Rgb<u8>) {
    for dy in -r..=r {
        for dx in -r..=r {
            let (x, y) = (cx + dx, cy + dy);
            if dx * dx + dy * dy <= r * r && x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
                img.put_pixel(x as u32, y as u32, c);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::UNKNOWN;

    #[test]
    fn previews_put_cells_and_points_where_they_are() {
        let floor = FloorFrame::new(Vec3::z(), 0.0, Vec3::x(), "given", 0);
        let grid = OccupancyGrid {
            width: 3,
            height: 2,
            resolution: 0.1,
            origin: [0.0, 0.0],
            // Bottom row first: occupied at (0, 0), free at (2, 1).
            cells: vec![OCCUPIED, UNKNOWN, UNKNOWN, UNKNOWN, UNKNOWN, FREE],
            floor,
            speckles_removed: 0,
        };
        let img = grid_image(&grid, &[]);
        let s = img.width() / 3;
        assert_eq!(img.height(), 2 * s);
        assert_eq!(img.get_pixel(0, 2 * s - 1).0, [20, 20, 20], "bottom-left occupied");
        assert_eq!(img.get_pixel(3 * s - 1, 0).0, [250, 250, 250], "top-right free");

        let mut cloud = PointCloud::colored();
        cloud.push([0.0, 0.0, 0.5], [255, 0, 0]);
        cloud.push([0.0, 0.0, 0.2], [0, 255, 0]);
        cloud.push([1.0, 1.0, 3.0], [0, 0, 255]); // above the cut: not drawn
        cloud.push([1.0, 0.5, 0.0], [9, 9, 9]);
        // Extent 1 m: 1 mm pixels would do for 1000 px, but pixels are at least 5 mm.
        let img = cloud_top_image(&cloud, &floor, 1.0, 0.0);
        assert_eq!((img.width(), img.height()), (201, 101));
        assert_eq!(img.get_pixel(0, 100).0, [255, 0, 0], "the highest point wins");
        assert_eq!(img.get_pixel(200, 0).0, [9, 9, 9]);
        assert_eq!(
            img.get_pixel(1, 99).0,
            [40, 40, 40],
            "points of no size cover one pixel"
        );
        // Points of 1.1 cm cover 3 x 3 pixels of 5 mm.
        let img = cloud_top_image(&cloud, &floor, 1.0, 0.011);
        assert_eq!(img.get_pixel(1, 99).0, [255, 0, 0]);
    }
}

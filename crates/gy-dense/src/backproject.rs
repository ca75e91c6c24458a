//! A keyframe's local cloud: depth back-projected with colour in the camera frame, without
//! invalid or unreliable depth and without the pixels of dynamic objects.

use gy_geom::PinholeCamera;

use crate::cloud::PointCloud;
use crate::dynamic::{background_limits, on_object};

/// How the pixels inside a dynamic box are treated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Masking {
    /// Every pixel in a box is dropped (GY-SLAM's method).
    WholeBox,
    /// Only the object and the box's bottom quarter (legs, at the floor's depth) are dropped;
    /// background clearly behind the object is kept ([`crate::dynamic::on_object`]).
    BoxDepth,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BackProjection {
    /// Every `stride`-th pixel in each direction.
    pub stride: usize,
    pub min_depth: f32,
    /// Readings beyond this are dropped: depth noise grows with the square of the distance,
    /// so far readings smear walls (ORB-SLAM's close/far threshold is the usual choice).
    pub max_depth: f32,
    pub masking: Masking,
    /// Boxes grown by this many pixels on each side (detector boxes are often tight).
    pub box_margin: f32,
}

impl Default for BackProjection {
    fn default() -> Self {
        BackProjection {
            stride: 4,
            min_depth: 0.1,
            max_depth: 4.0,
            masking: Masking::WholeBox,
            box_margin: 2.0,
        }
    }
}

/// One keyframe's pixels: RGB8 row-major and depth in metres (0 or non-finite: no reading).
pub struct KeyframeImage<'a> {
    pub width: usize,
    pub height: usize,
    pub rgb: &'a [u8],
    pub depth: &'a [f32],
    /// Dynamic boxes `x0 y0 x1 y1` in pixels.
    pub boxes: &'a [[f32; 4]],
}

/// The static points of one keyframe in its camera frame, with their colours, and the number
/// of pixels dropped as dynamic.
pub fn back_project(image: &KeyframeImage, camera: &PinholeCamera, options: &BackProjection) -> (PointCloud, usize) {
    let (w, h) = (image.width, image.height);
    let m = options.box_margin;
    let boxes: Vec<[f32; 4]> = image
        .boxes
        .iter()
        .map(|b| [b[0] - m, b[1] - m, b[2] + m, b[3] + m])
        .collect();
    let limits = match options.masking {
        Masking::WholeBox => vec![None; boxes.len()],
        Masking::BoxDepth => background_limits(&boxes, image.depth, w, h),
    };
    let stride = options.stride.max(1);
    let mut cloud = PointCloud::colored();
    let mut dynamic = 0;
    for y in (0..h).step_by(stride) {
        for x in (0..w).step_by(stride) {
            let z = image.depth[y * w + x];
            if !(z.is_finite() && z >= options.min_depth && z <= options.max_depth) {
                continue;
            }
            if !boxes.is_empty() && on_object(x as f32, y as f32, z, &boxes, &limits) {
                dynamic += 1;
                continue;
            }
            let p = camera.undistort_pixel(x as f64, y as f64);
            let q = camera.unproject_undistorted(p.x, p.y, z as f64);
            let c = &image.rgb[(y * w + x) * 3..(y * w + x) * 3 + 3];
            cloud.push([q.x as f32, q.y as f32, q.z as f32], [c[0], c[1], c[2]]);
        }
    }
    (cloud, dynamic)
}

#[cfg(test)]
mod tests {
    use super::*;
    use gy_geom::Distortion;

    #[test]
    fn points_land_where_the_pixels_look_and_objects_are_dropped() {
        let camera = PinholeCamera {
            fx: 100.0,
            fy: 100.0,
            cx: 20.0,
            cy: 20.0,
            width: 40,
            height: 40,
            distortion: Distortion::default(),
        };
        let (w, h) = (40, 40);
        let mut depth = vec![2.0f32; w * h];
        depth[0] = 0.0;
        depth[1] = 9.0;
        for y in 10..20 {
            for x in 10..20 {
                depth[y * w + x] = 1.0;
            }
        }
        let rgb = vec![7u8; w * h * 3];
        let boxes = [[8.0, 8.0, 30.0, 22.0]];
        let image = KeyframeImage {
            width: w,
            height: h,
            rgb: &rgb,
            depth: &depth,
            boxes: &boxes,
        };
        let options = BackProjection {
            stride: 1,
            box_margin: 0.0,
            masking: Masking::BoxDepth,
            ..BackProjection::default()
        };
        let (cloud, dynamic) = back_project(&image, &camera, &options);
        // The 10x10 object (rows 10..20) and the box's bottom quarter (rows 18..22, where
        // legs stand at the floor's depth: 4 x 22 pixels, 20 of them the object's); the wall
        // behind the object higher in the box is kept.
        assert_eq!(dynamic, 100 + 4 * 22 - 2 * 10);
        assert_eq!(cloud.len(), w * h - 2 - 168);
        let p = cloud.points[cloud.len() - 1]; // pixel (39, 39) at 2 m
        assert!((p[0] - 0.38).abs() < 1e-6 && (p[1] - 0.38).abs() < 1e-6 && p[2] == 2.0);
        let whole = BackProjection {
            masking: Masking::WholeBox,
            ..options
        };
        let (cloud, dynamic) = back_project(&image, &camera, &whole);
        assert_eq!(dynamic, 22 * 14);
        assert_eq!(cloud.len(), w * h - 2 - 22 * 14);
    }
}

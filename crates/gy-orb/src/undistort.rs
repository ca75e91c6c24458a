//! Keypoint undistortion and the undistorted image bounds, as ORB-SLAM's `Frame` computes them
//! (`UndistortKeyPoints`, `ComputeImageBounds`), for the cell grid and for projection.

use crate::KeyPoint;
use gy_geom::PinholeCamera;

/// Undistorted pixel positions of `keypoints` (unchanged when the camera has no distortion).
pub fn undistort_keypoints(keypoints: &[KeyPoint], camera: &PinholeCamera) -> Vec<(f32, f32)> {
    if camera.distortion.is_zero() {
        return keypoints.iter().map(|k| (k.x, k.y)).collect();
    }
    keypoints
        .iter()
        .map(|k| {
            let p = camera.undistort_pixel(k.x as f64, k.y as f64);
            (p.x as f32, p.y as f32)
        })
        .collect()
}

/// `(min_x, max_x, min_y, max_y)` of the undistorted image: the image corners undistorted, as
/// ORB-SLAM bounds its grid.
pub fn undistorted_bounds(camera: &PinholeCamera) -> (f32, f32, f32, f32) {
    let (w, h) = (camera.width as f64, camera.height as f64);
    if camera.distortion.is_zero() {
        return (0.0, w as f32, 0.0, h as f32);
    }
    let c: Vec<_> = [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)]
        .iter()
        .map(|&(u, v)| camera.undistort_pixel(u, v))
        .collect();
    let min_x = c[0].x.min(c[2].x);
    let max_x = c[1].x.max(c[3].x);
    let min_y = c[0].y.min(c[1].y);
    let max_y = c[2].y.max(c[3].y);
    (min_x as f32, max_x as f32, min_y as f32, max_y as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use gy_io::Settings;

    #[test]
    fn tum1_keypoints_move_outwards_at_the_corners() {
        let cam = Settings::preset("TUM1").unwrap().camera;
        let kp = |x, y| KeyPoint {
            x,
            y,
            level: 0,
            angle: 0.0,
            response: 0.0,
            size: 31.0,
        };
        let und = undistort_keypoints(&[kp(10.0, 10.0), kp(cam.cx as f32, cam.cy as f32)], &cam);
        // Undistorted positions re-project (with distortion) onto the detected pixels.
        let back = cam
            .project(&cam.unproject_undistorted(und[0].0 as f64, und[0].1 as f64, 1.0))
            .unwrap();
        assert!((back.x - 10.0).abs() < 1e-3 && (back.y - 10.0).abs() < 1e-3);
        assert!((und[1].0 - cam.cx as f32).abs() < 1e-3, "the principal point stays");
        let (x0, x1, y0, y1) = undistorted_bounds(&cam);
        assert!(x0 < x1 && y0 < y1);
        let plain = Settings::preset("TUM3").unwrap().camera;
        assert_eq!(undistorted_bounds(&plain), (0.0, 640.0, 0.0, 480.0));
    }
}

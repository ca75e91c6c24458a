//! Pinhole camera with OpenCV's radial-tangential ("plumb bob") distortion model, the model
//! ORB-SLAM's `Camera.k1..k3, p1, p2` (and `Camera1.*`) settings describe.

use crate::Vec3;
use nalgebra::Vector2;

/// OpenCV distortion coefficients `(k1, k2, p1, p2, k3)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    pub k3: f64,
}

impl Distortion {
    pub fn is_zero(&self) -> bool {
        self.k1 == 0.0 && self.k2 == 0.0 && self.p1 == 0.0 && self.p2 == 0.0 && self.k3 == 0.0
    }

    /// Distort normalised image coordinates.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        (xd, yd)
    }

    /// Invert [`Distortion::distort`] by fixed-point iteration (as OpenCV's `undistortPoints`),
    /// run to convergence rather than OpenCV's default five rounds.
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        if self.is_zero() {
            return (xd, yd);
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..50 {
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            let dx = 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
            let dy = self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
            let nx = (xd - dx) / radial;
            let ny = (yd - dy) / radial;
            let step = (nx - x).abs() + (ny - y).abs();
            x = nx;
            y = ny;
            if step < 1e-14 {
                break;
            }
        }
        (x, y)
    }
}

/// Intrinsics of a pinhole camera; pixel centres at integer coordinates (OpenCV convention).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeCamera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
    pub distortion: Distortion,
}

impl PinholeCamera {
    /// Project a point in camera coordinates (z forward) to distorted pixel coordinates.
    /// Returns `None` behind the camera.
    pub fn project(&self, p: &Vec3) -> Option<Vector2<f64>> {
        if p.z <= 0.0 {
            return None;
        }
        let (xd, yd) = self.distortion.distort(p.x / p.z, p.y / p.z);
        Some(Vector2::new(self.fx * xd + self.cx, self.fy * yd + self.cy))
    }

    /// Pixel (distorted) to undistorted pixel coordinates, as ORB-SLAM's `UndistortKeyPoints`.
    pub fn undistort_pixel(&self, u: f64, v: f64) -> Vector2<f64> {
        let (x, y) = self
            .distortion
            .undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        Vector2::new(self.fx * x + self.cx, self.fy * y + self.cy)
    }

    /// Back-project an undistorted pixel with metric depth `z` into camera coordinates.
    pub fn unproject_undistorted(&self, u: f64, v: f64, z: f64) -> Vec3 {
        Vec3::new((u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tum1() -> PinholeCamera {
        PinholeCamera {
            fx: 517.306408,
            fy: 516.469215,
            cx: 318.643040,
            cy: 255.313989,
            width: 640,
            height: 480,
            distortion: Distortion {
                k1: 0.262383,
                k2: -0.953104,
                p1: -0.005358,
                p2: 0.002628,
                k3: 1.163314,
            },
        }
    }

    #[test]
    fn undistort_inverts_distort_over_the_image() {
        let cam = tum1();
        for &(u, v) in &[(0.0, 0.0), (639.0, 479.0), (320.0, 240.0), (100.0, 400.0)] {
            let und = cam.undistort_pixel(u, v);
            let p = cam.unproject_undistorted(und.x, und.y, 2.0);
            let back = cam.project(&p).unwrap();
            assert!(
                (back.x - u).abs() < 1e-8 && (back.y - v).abs() < 1e-8,
                "{u},{v} -> {back:?}"
            );
        }
    }

    #[test]
    fn points_behind_the_camera_do_not_project() {
        assert!(tum1().project(&Vec3::new(0.0, 0.0, -1.0)).is_none());
    }
}

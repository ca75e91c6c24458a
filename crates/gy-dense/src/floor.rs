//! The floor plane and the map frame of the 2D grid: heights are measured from the floor along
//! its upward normal; the grid's x axis is the first camera's viewing direction laid on the
//! floor. The floor is found in the dense cloud near a gravity guess (the keyframes' mean
//! "down" axis: an RGB-D camera on a robot, or held by hand, is roughly upright), or given.
//! Hand-written RANSAC: a plane with a tilt limit and a "nothing below the floor" score is a
//! few lines, and no maintained Rust crate offers constrained plane RANSAC.

use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::cloud::PointCloud;

pub type Vec3 = Vector3<f64>;

/// Points of the cloud the plane search looks at (a seeded sample of them).
const SAMPLE: usize = 20_000;
/// RANSAC hypotheses.
const ITERATIONS: usize = 1000;
/// A point within this distance of a plane supports it (m).
const INLIER: f64 = 0.03;
/// A point this far below a plane counts against it: the floor has nothing under it (m).
const BELOW: f64 = 0.06;
/// The plane's normal must stay within this angle of the gravity guess (degrees).
const MAX_TILT_DEG: f64 = 25.0;

/// A plane `normal . p + offset = 0` with `normal` pointing up, and the grid axes on it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorFrame {
    pub normal: Vec3,
    pub offset: f64,
    pub x_axis: Vec3,
    pub y_axis: Vec3,
    /// How the plane was obtained: "fitted", "lowest points" or "given".
    pub source: &'static str,
    /// Points that supported the fit (0 when given).
    pub support: usize,
}

impl FloorFrame {
    /// A frame on the plane `normal . p + offset = 0`, x along `forward` laid on it.
    pub fn new(normal: Vec3, offset: f64, forward: Vec3, source: &'static str, support: usize) -> FloorFrame {
        let scale = normal.norm();
        let n = normal / scale;
        let offset = offset / scale;
        let mut x = forward - n * forward.dot(&n);
        if x.norm() < 1e-6 {
            // Looking straight down: any horizontal direction will do.
            x = n
                .cross(&Vec3::x())
                .try_normalize(1e-9)
                .unwrap_or_else(|| n.cross(&Vec3::y()));
        }
        let x = x.normalize();
        FloorFrame {
            normal: n,
            offset,
            x_axis: x,
            y_axis: n.cross(&x),
            source,
            support,
        }
    }

    pub fn height(&self, p: &Vec3) -> f64 {
        self.normal.dot(p) + self.offset
    }

    /// Coordinates in the grid frame (x, y on the floor).
    pub fn planar(&self, p: &Vec3) -> (f64, f64) {
        (self.x_axis.dot(p), self.y_axis.dot(p))
    }
}

/// The floor of `cloud`, given a guess of gravity's direction (`down`) and the direction the
/// grid's x axis should follow. Seeded RANSAC over near-horizontal planes, scored by their
/// support minus twice the points found below them (so a table top loses to the floor under
/// it), then a least-squares fit to the winner's inliers. Without any near-horizontal plane,
/// the plane under the lowest points. `None` for a cloud without finite points.
pub fn estimate_floor(cloud: &PointCloud, down: Vec3, forward: Vec3) -> Option<FloorFrame> {
    let up = -down.try_normalize(1e-9)?;
    let all: Vec<Vec3> = cloud
        .points
        .iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .map(to_vec)
        .collect();
    if all.is_empty() {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(0x0f100e);
    let sample: Vec<Vec3> = if all.len() > SAMPLE {
        (0..SAMPLE).map(|_| all[rng.gen_range(0..all.len())]).collect()
    } else {
        all.clone()
    };
    let min_cos = MAX_TILT_DEG.to_radians().cos();
    let mut best: Option<(i64, Vec3, f64)> = None;
    for _ in 0..ITERATIONS {
        let idx: Vec<usize> = (0..3).map(|_| rng.gen_range(0..sample.len())).collect();
        let (a, b, c) = (sample[idx[0]], sample[idx[1]], sample[idx[2]]);
        let Some(mut n) = (b - a).cross(&(c - a)).try_normalize(1e-9) else {
            continue;
        };
        if n.dot(&up) < 0.0 {
            n = -n;
        }
        if n.dot(&up) < min_cos {
            continue;
        }
        let offset = -n.dot(&a);
        let (mut inliers, mut below) = (0i64, 0i64);
        for p in &sample {
            let h = n.dot(p) + offset;
            if h.abs() <= INLIER {
                inliers += 1;
            } else if h < -BELOW {
                below += 1;
            }
        }
        let score = inliers - 2 * below;
        if best.is_none_or(|(s, ..)| score > s) {
            best = Some((score, n, offset));
        }
    }
    if let Some((score, n, offset)) = best.filter(|(s, ..)| *s > 0) {
        let _ = score;
        let near: Vec<Vec3> = all
            .iter()
            .copied()
            .filter(|p| (n.dot(p) + offset).abs() <= INLIER)
            .collect();
        if let Some((fitted, centroid)) = fit_plane(&near) {
            let fitted = if fitted.dot(&up) < 0.0 { -fitted } else { fitted };
            if fitted.dot(&up) >= min_cos {
                return Some(FloorFrame::new(
                    fitted,
                    -fitted.dot(&centroid),
                    forward,
                    "fitted",
                    near.len(),
                ));
            }
        }
        return Some(FloorFrame::new(n, offset, forward, "fitted", near.len()));
    }
    // No horizontal plane: the floor is put under the lowest points (1st percentile).
    let mut heights: Vec<f64> = all.iter().map(|p| up.dot(p)).collect();
    let k = heights.len() / 100;
    let (_, low, _) = heights.select_nth_unstable_by(k, f64::total_cmp);
    Some(FloorFrame::new(up, -*low, forward, "lowest points", 0))
}

/// Least-squares plane through `points`: its unit normal (smallest eigenvector of the
/// covariance) and the centroid.
fn fit_plane(points: &[Vec3]) -> Option<(Vec3, Vec3)> {
    if points.len() < 3 {
        return None;
    }
    let centroid = points.iter().sum::<Vec3>() / points.len() as f64;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - centroid;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let (k, _) = eig.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    Some((eig.eigenvectors.column(k).into_owned(), centroid))
}

fn to_vec(p: &[f32; 3]) -> Vec3 {
    Vec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_a_tilted_floor_under_a_table() {
        // World: y down (a camera frame), floor at y = 1.2 tilted by 5 degrees about x, a table
        // top at y = 0.45 with more points than the floor.
        let tilt = 5f64.to_radians();
        let mut cloud = PointCloud::new();
        for i in 0..60 {
            for j in 0..60 {
                let (x, z) = (i as f64 * 0.05 - 1.5, j as f64 * 0.05 + 0.5);
                cloud.points.push([x as f32, (1.2 + z * tilt.tan()) as f32, z as f32]);
            }
        }
        for i in 0..100 {
            for j in 0..60 {
                cloud
                    .points
                    .push([(i as f64 * 0.01) as f32, 0.45, (1.0 + j as f64 * 0.01) as f32]);
            }
        }
        let f = estimate_floor(&cloud, Vec3::y(), Vec3::z()).unwrap();
        assert_eq!(f.source, "fitted");
        let expected = Vec3::new(0.0, -tilt.cos(), tilt.sin());
        assert!((f.normal - expected).norm() < 1e-3, "{:?}", f.normal);
        assert!(f.height(&Vec3::new(0.0, 1.2, 0.0)).abs() < 1e-3);
        assert!((f.height(&Vec3::new(0.5, 0.45, 1.2)) - 0.853).abs() < 0.01);
        assert!(f.x_axis.dot(&Vec3::z()) > 0.99 && f.y_axis.dot(&f.normal).abs() < 1e-9);
        assert!(estimate_floor(&PointCloud::new(), Vec3::y(), Vec3::z()).is_none());
    }
}

//! Umeyama's least-squares similarity between two registered point sets
//! (S. Umeyama, IEEE PAMI 13(4), 1991), written to follow evo's `geometry.umeyama_alignment`
//! step by step so that aligned trajectories agree with evo to machine precision.

use crate::{Mat3, Sim3, Vec3};
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum GeometryError {
    #[error("point sets differ in size ({0} vs {1})")]
    SizeMismatch(usize, usize),
    #[error("Umeyama alignment needs at least one point pair")]
    Empty,
    #[error(
        "degenerate covariance rank: the points are (nearly) collinear or identical, Umeyama alignment is not possible"
    )]
    Degenerate,
}

/// Find `Sim3` minimising `sum |y_i - (c R x_i + t)|^2`; with `with_scale == false`, `c = 1`.
pub fn umeyama_alignment(x: &[Vec3], y: &[Vec3], with_scale: bool) -> Result<Sim3, GeometryError> {
    if x.len() != y.len() {
        return Err(GeometryError::SizeMismatch(x.len(), y.len()));
    }
    if x.is_empty() {
        return Err(GeometryError::Empty);
    }
    let n = x.len() as f64;
    let mean_x = x.iter().fold(Vec3::zeros(), |acc, p| acc + p) / n;
    let mean_y = y.iter().fold(Vec3::zeros(), |acc, p| acc + p) / n;

    // Variance of x (eq. 36) and covariance (eq. 38).
    let sigma_x = x.iter().map(|p| (p - mean_x).norm_squared()).sum::<f64>() / n;
    let mut outer_sum = Mat3::zeros();
    for (px, py) in x.iter().zip(y) {
        outer_sum += (py - mean_y) * (px - mean_x).transpose();
    }
    let cov_xy = outer_sum / n;

    let svd = cov_xy.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(GeometryError::Degenerate);
    };
    let d = svd.singular_values;
    // Rank check exactly as evo: at least m-1 singular values above machine epsilon.
    if d.iter().filter(|&&s| s > f64::EPSILON).count() < 2 {
        return Err(GeometryError::Degenerate);
    }
    // nalgebra does not sort singular values; the reflection fix must flip the smallest one.
    let smallest = (0..3).min_by(|&a, &b| d[a].total_cmp(&d[b])).unwrap_or(2);
    let mut s = Mat3::identity();
    if u.determinant() * v_t.determinant() < 0.0 {
        s[(smallest, smallest)] = -1.0;
    }
    let rotation = u * s * v_t;
    let scale = if with_scale {
        let trace_ds: f64 = (0..3).map(|k| d[k] * s[(k, k)]).sum();
        trace_ds / sigma_x
    } else {
        1.0
    };
    let translation = mean_y - scale * (rotation * mean_x);
    Ok(Sim3 {
        rotation,
        translation,
        scale,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_points(n: usize, rng: &mut ChaCha8Rng) -> Vec<Vec3> {
        (0..n)
            .map(|_| {
                Vec3::new(
                    rng.gen_range(-2.0..2.0),
                    rng.gen_range(-2.0..2.0),
                    rng.gen_range(-1.0..1.0),
                )
            })
            .collect()
    }

    #[test]
    fn recovers_a_known_similarity_exactly() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let x = random_points(50, &mut rng);
        let r = UnitQuaternion::from_euler_angles(0.4, -1.1, 2.5);
        let truth = Sim3 {
            rotation: *r.to_rotation_matrix().matrix(),
            translation: Vec3::new(3.0, -1.0, 0.5),
            scale: 1.7,
        };
        let y: Vec<Vec3> = x.iter().map(|p| truth.transform_point(p)).collect();
        let est = umeyama_alignment(&x, &y, true).unwrap();
        assert!((est.rotation - truth.rotation).norm() < 1e-12);
        assert!((est.translation - truth.translation).norm() < 1e-12);
        assert!((est.scale - truth.scale).abs() < 1e-12);
        let rigid = umeyama_alignment(&x, &y, false).unwrap();
        assert_eq!(rigid.scale, 1.0);
        assert!(
            (rigid.rotation - truth.rotation).norm() < 1e-12,
            "rotation is scale-independent"
        );
    }

    #[test]
    fn planar_points_give_a_proper_rotation() {
        // Points in a plane make the smallest singular value zero; the result must still be a
        // rotation (det +1), not a reflection.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let x: Vec<Vec3> = (0..30).map(|_| Vec3::new(rng.gen(), rng.gen(), 0.0)).collect();
        let r = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.9);
        let y: Vec<Vec3> = x.iter().map(|p| r * p).collect();
        let est = umeyama_alignment(&x, &y, false).unwrap();
        assert!((est.rotation.determinant() - 1.0).abs() < 1e-12);
        for (p, q) in x.iter().zip(&y) {
            assert!((est.transform_point(p) - q).norm() < 1e-12);
        }
    }

    #[test]
    fn degenerate_and_mismatched_inputs_are_errors() {
        let x = vec![Vec3::new(1.0, 2.0, 3.0); 5];
        assert_eq!(umeyama_alignment(&x, &x, false), Err(GeometryError::Degenerate));
        assert_eq!(
            umeyama_alignment(&x, &x[..2], false),
            Err(GeometryError::SizeMismatch(5, 2))
        );
        assert_eq!(umeyama_alignment(&[], &[], false), Err(GeometryError::Empty));
    }
}

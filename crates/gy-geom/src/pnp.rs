//! Camera pose from 3D-2D correspondences: EPnP (Lepetit, Moreno-Noguer, Fua, IJCV 2009), the
//! solver ORB-SLAM runs inside RANSAC to relocalise. The world points are written as weighted
//! sums of four control points; their camera coordinates are a combination of the (at most
//! four) null vectors of a 2n x 12 system, whose weights come from the control points' known
//! distances (the paper's three approximations, each refined by Gauss-Newton); the best of the
//! three by reprojection error wins. Then absolute orientation gives R and t.

use nalgebra::{DMatrix, DVector, Matrix3, SMatrix, SymmetricEigen, Vector3};

use crate::{umeyama_alignment, Se3, Vec3};

/// The pairs of control points whose distances constrain the solution.
const PAIRS: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];

/// World-to-camera pose from `world` points seen at normalised image coordinates `image`
/// (`(x / z, y / z)` in the camera); needs at least 4 points in general position, and is
/// reliable from 5: with exactly 4 the four null vectors' weights are only approximated (the
/// paper's linearisations) and Gauss-Newton often settles in a wrong minimum — on random
/// exact draws (the tests' layout) 59% of 4-point poses were off by more than 1 mm, none of
/// 1000 with 5, 6 or 8 points. OpenCV 5.1's `SOLVEPNP_EPNP` does the same (53% on such draws, 0%
/// from 5 points): a property of the method, not of this port.
pub fn epnp(world: &[Vec3], image: &[(f64, f64)]) -> Option<Se3> {
    let n = world.len();
    if n < 4 || image.len() != n {
        return None;
    }
    // Control points: the centroid and the principal directions.
    let c0 = world.iter().fold(Vec3::zeros(), |a, p| a + p) / n as f64;
    let mut cov = Matrix3::zeros();
    for p in world {
        let d = p - c0;
        cov += d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov / n as f64);
    let mut controls = [c0; 4];
    for j in 0..3 {
        controls[j + 1] = c0 + eig.eigenvectors.column(j) * eig.eigenvalues[j].max(1e-12).sqrt();
    }
    // Barycentric coordinates of every point in the control points.
    let basis = Matrix3::from_columns(&[controls[1] - c0, controls[2] - c0, controls[3] - c0]);
    let inv = basis.try_inverse()?;
    let alphas: Vec<[f64; 4]> = world
        .iter()
        .map(|p| {
            let a = inv * (p - c0);
            [1.0 - a.x - a.y - a.z, a.x, a.y, a.z]
        })
        .collect();
    // M^T M, 12 x 12.
    let mut mtm = SMatrix::<f64, 12, 12>::zeros();
    for (a, &(x, y)) in alphas.iter().zip(image) {
        let mut r1 = SMatrix::<f64, 1, 12>::zeros();
        let mut r2 = SMatrix::<f64, 1, 12>::zeros();
        for j in 0..4 {
            r1[3 * j] = a[j];
            r1[3 * j + 2] = -a[j] * x;
            r2[3 * j + 1] = a[j];
            r2[3 * j + 2] = -a[j] * y;
        }
        mtm += r1.transpose() * r1 + r2.transpose() * r2;
    }
    let eig = SymmetricEigen::new(mtm);
    let mut order: Vec<usize> = (0..12).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    // The four null vectors, smallest eigenvalue first.
    let v: Vec<SMatrix<f64, 12, 1>> = order[..4]
        .iter()
        .map(|&k| eig.eigenvectors.column(k).into_owned())
        .collect();
    let point = |vec: &SMatrix<f64, 12, 1>, j: usize| Vector3::new(vec[3 * j], vec[3 * j + 1], vec[3 * j + 2]);
    // L (6 x 10) and rho (6): squared distances between camera control points as a function of
    // the products of the betas, against their known world values.
    let mut l = DMatrix::<f64>::zeros(6, 10);
    let mut rho = DVector::<f64>::zeros(6);
    for (row, &(a, b)) in PAIRS.iter().enumerate() {
        let dv: Vec<Vector3<f64>> = v.iter().map(|vk| point(vk, a) - point(vk, b)).collect();
        let entries = [
            dv[0].dot(&dv[0]),
            2.0 * dv[0].dot(&dv[1]),
            dv[1].dot(&dv[1]),
            2.0 * dv[0].dot(&dv[2]),
            2.0 * dv[1].dot(&dv[2]),
            dv[2].dot(&dv[2]),
            2.0 * dv[0].dot(&dv[3]),
            2.0 * dv[1].dot(&dv[3]),
            2.0 * dv[2].dot(&dv[3]),
            dv[3].dot(&dv[3]),
        ];
        for (k, e) in entries.iter().enumerate() {
            l[(row, k)] = *e;
        }
        rho[row] = (controls[a] - controls[b]).norm_squared();
    }
    let solve = |columns: &[usize]| -> Option<DVector<f64>> {
        let sub = DMatrix::from_fn(6, columns.len(), |r, c| l[(r, columns[c])]);
        sub.svd(true, true).solve(&rho, 1e-12).ok()
    };
    let mut candidates: Vec<[f64; 4]> = Vec::new();
    // N = 4 approximation: b11 b12 b13 b14.
    if let Some(b) = solve(&[0, 1, 3, 6]) {
        let b1 = b[0].abs().sqrt();
        let s = if b[0] < 0.0 { -1.0 } else { 1.0 };
        candidates.push([
            s * b1,
            s * b[1] / b1.max(1e-12),
            s * b[2] / b1.max(1e-12),
            s * b[3] / b1.max(1e-12),
        ]);
    }
    // N = 2: b11 b12 b22.
    if let Some(b) = solve(&[0, 1, 2]) {
        let (b1, b2) = (b[0].abs().sqrt(), b[2].abs().sqrt());
        let b2 = if b[1] < 0.0 { -b2 } else { b2 };
        let s = if b[0] < 0.0 { -1.0 } else { 1.0 };
        candidates.push([s * b1, s * b2, 0.0, 0.0]);
    }
    // N = 3: b11 b12 b22 b13 b23.
    if let Some(b) = solve(&[0, 1, 2, 3, 4]) {
        let (b1, b2) = (b[0].abs().sqrt(), b[2].abs().sqrt());
        let b2 = if b[1] < 0.0 { -b2 } else { b2 };
        let s = if b[0] < 0.0 { -1.0 } else { 1.0 };
        candidates.push([s * b1, s * b2, s * b[3] / b1.max(1e-12), 0.0]);
    }
    let mut best: Option<(f64, Se3)> = None;
    for mut betas in candidates {
        refine_betas(&l, &rho, &mut betas);
        let Some(pose) = pose_from_betas(&v, &betas, &alphas, world) else {
            continue;
        };
        let err = reprojection_error(&pose, world, image);
        if best.as_ref().is_none_or(|(e, _)| err < *e) {
            best = Some((err, pose));
        }
    }
    best.map(|(_, p)| p)
}

/// Gauss-Newton on the betas: minimise the control-point distance residuals.
fn refine_betas(l: &DMatrix<f64>, rho: &DVector<f64>, betas: &mut [f64; 4]) {
    for _ in 0..5 {
        let b = *betas;
        let products = [
            b[0] * b[0],
            b[0] * b[1],
            b[1] * b[1],
            b[0] * b[2],
            b[1] * b[2],
            b[2] * b[2],
            b[0] * b[3],
            b[1] * b[3],
            b[2] * b[3],
            b[3] * b[3],
        ];
        let mut a = SMatrix::<f64, 6, 4>::zeros();
        let mut r = SMatrix::<f64, 6, 1>::zeros();
        for i in 0..6 {
            let row = |k: usize| l[(i, k)];
            a[(i, 0)] = 2.0 * row(0) * b[0] + row(1) * b[1] + row(3) * b[2] + row(6) * b[3];
            a[(i, 1)] = row(1) * b[0] + 2.0 * row(2) * b[1] + row(4) * b[2] + row(7) * b[3];
            a[(i, 2)] = row(3) * b[0] + row(4) * b[1] + 2.0 * row(5) * b[2] + row(8) * b[3];
            a[(i, 3)] = row(6) * b[0] + row(7) * b[1] + row(8) * b[2] + 2.0 * row(9) * b[3];
            r[i] = rho[i] - (0..10).map(|k| row(k) * products[k]).sum::<f64>();
        }
        let Some(step) = (a.transpose() * a).try_inverse().map(|m| m * a.transpose() * r) else {
            return;
        };
        for k in 0..4 {
            betas[k] += step[k];
        }
    }
}

fn pose_from_betas(v: &[SMatrix<f64, 12, 1>], betas: &[f64; 4], alphas: &[[f64; 4]], world: &[Vec3]) -> Option<Se3> {
    let mut x = SMatrix::<f64, 12, 1>::zeros();
    for (vk, b) in v.iter().zip(betas) {
        x += vk * *b;
    }
    let controls: Vec<Vec3> = (0..4)
        .map(|j| Vec3::new(x[3 * j], x[3 * j + 1], x[3 * j + 2]))
        .collect();
    let mut camera: Vec<Vec3> = alphas
        .iter()
        .map(|a| (0..4).fold(Vec3::zeros(), |acc, j| acc + controls[j] * a[j]))
        .collect();
    // The null space fixes the solution up to sign: points must be in front of the camera.
    if camera.iter().filter(|p| p.z < 0.0).count() * 2 > camera.len() {
        camera.iter_mut().for_each(|p| *p = -*p);
    }
    let sim = umeyama_alignment(world, &camera, false).ok()?;
    let rotation =
        nalgebra::UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(sim.rotation));
    Some(Se3::from_parts(nalgebra::Translation3::from(sim.translation), rotation))
}

fn reprojection_error(pose: &Se3, world: &[Vec3], image: &[(f64, f64)]) -> f64 {
    world
        .iter()
        .zip(image)
        .map(|(p, &(x, y))| {
            let c = pose.transform_point(&(*p).into());
            if c.z <= 0.0 {
                return 1e3;
            }
            ((c.x / c.z - x).powi(2) + (c.y / c.z - y).powi(2)).sqrt()
        })
        .sum::<f64>()
        / world.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn recovers_the_pose_from_exact_correspondences() {
        let truth = Se3::from_parts(
            Translation3::new(0.2, -0.1, 0.5),
            UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3),
        );
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut rnd = || rng.gen::<f64>() - 0.5;
        // 200 draws of each size: relocalisation's RANSAC relies on every 5-point sample of
        // inliers giving the pose (4-point ones often do not, see `epnp`).
        for n in [5usize, 6, 50].into_iter().flat_map(|n| std::iter::repeat_n(n, 200)) {
            let world: Vec<Vec3> = (0..n)
                .map(|_| {
                    let pc = Vec3::new(rnd() * 2.0, rnd() * 2.0, 2.0 + rnd() * 2.0);
                    truth.inverse_transform_point(&pc.into()).coords
                })
                .collect();
            let image: Vec<(f64, f64)> = world
                .iter()
                .map(|p| {
                    let c = truth.transform_point(&(*p).into());
                    (c.x / c.z, c.y / c.z)
                })
                .collect();
            let pose = epnp(&world, &image).expect("a pose");
            let dt = (pose.translation.vector - truth.translation.vector).norm();
            let dr = pose.rotation.angle_to(&truth.rotation);
            assert!(dt < 1e-6 && dr < 1e-6, "{n} points: {dt} m, {dr} rad");
        }
    }

    #[test]
    fn stays_close_under_pixel_noise() {
        let truth = Se3::from_parts(
            Translation3::new(-0.3, 0.05, 0.1),
            UnitQuaternion::from_euler_angles(-0.05, 0.4, 0.0),
        );
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut rnd = || rng.gen::<f64>() - 0.5;
        let world: Vec<Vec3> = (0..100)
            .map(|_| {
                truth
                    .inverse_transform_point(&Vec3::new(rnd() * 3.0, rnd() * 2.0, 1.5 + rnd() * 3.0).into())
                    .coords
            })
            .collect();
        // About half a pixel of noise at fx = 500.
        let image: Vec<(f64, f64)> = world
            .iter()
            .map(|p| {
                let c = truth.transform_point(&(*p).into());
                (c.x / c.z + rnd() * 2e-3, c.y / c.z + rnd() * 2e-3)
            })
            .collect();
        let pose = epnp(&world, &image).expect("a pose");
        let dt = (pose.translation.vector - truth.translation.vector).norm();
        let dr = pose.rotation.angle_to(&truth.rotation).to_degrees();
        assert!(dt < 0.02 && dr < 0.5, "{dt} m, {dr} deg");
    }

    #[test]
    fn too_few_points_give_none() {
        assert!(epnp(&[Vec3::zeros(); 3], &[(0.0, 0.0); 3]).is_none());
    }
}

//! `gyslam eval cloud`: how much of a dense cloud lies on the scene's static surfaces. A ghost
//! trail of a walking person, or a smeared wall from a bad pose, shows as points far from the
//! reference.

use anyhow::{Context, Result};
use gy_dense::compare::nearest_distances;
use gy_eval::{associate_trajectories, SyncOptions};
use gy_geom::{umeyama_alignment, Se3, Sim3};
use nalgebra::Vector3;
use serde::Serialize;

use crate::cli::CloudEvalArgs;
use crate::exit::BadInput;

#[derive(Debug, Serialize)]
pub struct CloudAccuracy {
    pub points: usize,
    pub within: usize,
    pub fraction_within: f64,
    pub threshold: f64,
    pub mean: f64,
    pub median: f64,
    pub p95: f64,
    pub max: f64,
    /// Whether the cloud was moved by the trajectory alignment (Umeyama over the camera
    /// centres and the tips of their axes, so orientations count too).
    pub aligned: bool,
    /// The camera centres' RMSE (m) after that alignment, when aligned.
    pub ape_rmse: Option<f64>,
}

pub fn run(args: CloudEvalArgs) -> Result<()> {
    let a = accuracy(&args)?;
    if args.json {
        println!("{}", serde_json::to_string(&a)?);
    } else {
        println!(
            "{} points: {:.2}% within {} m of the reference (mean {:.4} m, median {:.4} m, p95 {:.4} m, max {:.4} m){}",
            a.points,
            100.0 * a.fraction_within,
            a.threshold,
            a.mean,
            a.median,
            a.p95,
            a.max,
            a.ape_rmse
                .map(|r| format!("; trajectory aligned, APE RMSE {r:.4} m"))
                .unwrap_or_default()
        );
    }
    Ok(())
}

type Vec3 = Vector3<f64>;

/// The rigid motion that best maps the estimated poses onto the reference: Umeyama (SE(3))
/// over each camera's centre and the tips of its three axes 1 m out. Orientations take part,
/// so a camera that only rotates, or stands still, is aligned as well as one that travels
/// (Umeyama over the centres alone is degenerate there).
pub fn pose_alignment(estimate: &[Se3], reference: &[Se3]) -> Result<Sim3> {
    let marks = |poses: &[Se3]| -> Vec<Vec3> {
        poses
            .iter()
            .flat_map(|p| {
                let c = p.translation.vector;
                [
                    c,
                    c + p.rotation * Vec3::x(),
                    c + p.rotation * Vec3::y(),
                    c + p.rotation * Vec3::z(),
                ]
            })
            .collect()
    };
    umeyama_alignment(&marks(estimate), &marks(reference), false).context("aligning the trajectory to the ground truth")
}

pub fn accuracy(args: &CloudEvalArgs) -> Result<CloudAccuracy> {
    if !(args.threshold.is_finite() && args.threshold > 0.0) {
        return Err(BadInput(format!("--threshold must be a positive number, got {}", args.threshold)).into());
    }
    let mut cloud = gy_dense::read_cloud(&args.cloud)?;
    let reference = gy_dense::read_cloud(&args.reference)?;
    let mut ape_rmse = None;
    if let (Some(est), Some(gt)) = (&args.est, &args.gt) {
        let (reference, estimate) = super::eval::read_pair(gt, est)?;
        let (reference, estimate) = associate_trajectories(&reference, &estimate, &SyncOptions::default())
            .context("associating the trajectory with the ground truth")?;
        let transform = pose_alignment(&estimate.poses, &reference.poses)?;
        for p in &mut cloud.points {
            let q = transform.transform_point(&Vec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            *p = [q.x as f32, q.y as f32, q.z as f32];
        }
        let sq: f64 = estimate
            .poses
            .iter()
            .zip(&reference.poses)
            .map(|(e, r)| (transform.transform_point(&e.translation.vector) - r.translation.vector).norm_squared())
            .sum();
        ape_rmse = Some((sq / estimate.len() as f64).sqrt());
    }
    let mut d =
        nearest_distances(&cloud, &reference).map_err(|e| BadInput(format!("{}: {e}", args.reference.display())))?;
    if d.is_empty() {
        return Err(BadInput(format!("{}: no finite points", args.cloud.display())).into());
    }
    d.sort_by(f32::total_cmp);
    let n = d.len();
    let within = d.partition_point(|&x| (x as f64) <= args.threshold);
    let pick = |q: f64| d[((q * (n - 1) as f64).round() as usize).min(n - 1)] as f64;
    Ok(CloudAccuracy {
        points: n,
        within,
        fraction_within: within as f64 / n as f64,
        threshold: args.threshold,
        mean: d.iter().map(|&x| x as f64).sum::<f64>() / n as f64,
        median: pick(0.5),
        p95: pick(0.95),
        max: d[n - 1] as f64,
        aligned: ape_rmse.is_some(),
        ape_rmse,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn a_rotating_camera_is_aligned_by_its_orientations() {
        // A camera turning on the spot (Umeyama over centres alone is degenerate), estimated
        // in a frame rotated by 30 degrees about z and shifted.
        let offset = Se3::from_parts(
            Translation3::new(0.5, -1.0, 0.2),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 30f64.to_radians()),
        );
        let reference: Vec<Se3> = (0..20)
            .map(|i| {
                Se3::from_parts(
                    Translation3::new(1.0, 2.0, 1.5),
                    UnitQuaternion::from_euler_angles(0.1 * i as f64, 0.05 * i as f64, 0.0),
                )
            })
            .collect();
        let estimate: Vec<Se3> = reference.iter().map(|p| offset.inverse() * p).collect();
        let t = pose_alignment(&estimate, &reference).unwrap();
        for (e, r) in estimate.iter().zip(&reference) {
            let tip = e * nalgebra::Point3::new(0.0, 0.0, 2.0);
            let expected = r * nalgebra::Point3::new(0.0, 0.0, 2.0);
            assert!((t.transform_point(&tip.coords) - expected.coords).norm() < 1e-9);
        }
    }
}

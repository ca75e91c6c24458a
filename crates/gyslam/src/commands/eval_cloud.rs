//! `gyslam eval cloud`: how much of a dense cloud lies on the scene's static surfaces. A ghost
//! trail of a walking person, or a smeared wall from a bad pose, shows as points far from the
//! reference.

use anyhow::{Context, Result};
use gy_dense::compare::nearest_distances;
use gy_eval::{Alignment, ApeOptions};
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
    /// Whether the cloud was moved by the trajectory alignment.
    pub aligned: bool,
    /// The aligned trajectory's APE RMSE (m), when aligned.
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

pub fn accuracy(args: &CloudEvalArgs) -> Result<CloudAccuracy> {
    if !(args.threshold.is_finite() && args.threshold > 0.0) {
        return Err(BadInput(format!("--threshold must be a positive number, got {}", args.threshold)).into());
    }
    let mut cloud = gy_dense::read_cloud(&args.cloud)?;
    let reference = gy_dense::read_cloud(&args.reference)?;
    let mut ape_rmse = None;
    if let (Some(est), Some(gt)) = (&args.est, &args.gt) {
        let (reference, estimate) = super::eval::read_pair(gt, est)?;
        let result = gy_eval::ape(
            &reference,
            &estimate,
            &ApeOptions {
                alignment: Alignment::Se3,
                ..Default::default()
            },
        )
        .context("aligning the trajectory to the ground truth")?;
        for p in &mut cloud.points {
            let q = result
                .transform
                .transform_point(&nalgebra::Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            *p = [q.x as f32, q.y as f32, q.z as f32];
        }
        ape_rmse = Some(result.stats.rmse);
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

//! Absolute and relative pose errors (APE, RPE) with evo's definitions.
//!
//! - APE, translation: `|t_est - t_ref|` per associated pose; angle: the rotation angle of
//!   `est^-1 * ref`.
//! - RPE for a pair `(i, j)`: `E = (ref_i^-1 ref_j)^-1 (est_i^-1 est_j)`; translation: `|t(E)|`,
//!   angle: the rotation angle of `E`. Pairs are consecutive (`i, i+delta, i+2 delta, ...`) in
//!   frames, or by travelled path length in metres, chosen on the estimate's poses as evo does by
//!   default (`--pairs-from-reference` chooses on the reference), or all pairs (`--all-pairs`).

use crate::align::{align_trajectory, Alignment};
use crate::stats::Statistics;
use crate::sync::{associate_trajectories, SyncOptions};
use crate::EvalError;
use gy_geom::{rotation_angle, Se3, Sim3};
use gy_io::Trajectory;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    Ape,
    Rpe,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PoseRelation {
    /// Translation part (metres); evo's `trans_part`, CLI name `trans`.
    #[default]
    TranslationPart,
    /// Rotation angle in degrees; evo's `angle_deg`.
    RotationAngleDeg,
    /// Rotation angle in radians; evo's `angle_rad`.
    RotationAngleRad,
}

impl PoseRelation {
    /// evo's wording, e.g. "translation part".
    pub fn name(&self) -> &'static str {
        match self {
            PoseRelation::TranslationPart => "translation part",
            PoseRelation::RotationAngleDeg => "rotation angle in degrees",
            PoseRelation::RotationAngleRad => "rotation angle in radians",
        }
    }

    pub fn unit(&self) -> &'static str {
        match self {
            PoseRelation::TranslationPart => "m",
            PoseRelation::RotationAngleDeg => "deg",
            PoseRelation::RotationAngleRad => "rad",
        }
    }

    /// The error of one error pose `e`.
    fn error_of(&self, e: &Se3) -> f64 {
        match self {
            PoseRelation::TranslationPart => e.translation.vector.norm(),
            PoseRelation::RotationAngleDeg => rotation_angle(&e.rotation).to_degrees(),
            PoseRelation::RotationAngleRad => rotation_angle(&e.rotation),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DeltaUnit {
    /// Poses apart (`f`).
    #[default]
    Frames,
    /// Metres of travelled path apart (`m`).
    Meters,
}

impl DeltaUnit {
    pub fn name(&self) -> &'static str {
        match self {
            DeltaUnit::Frames => "frames",
            DeltaUnit::Meters => "m",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ApeOptions {
    pub sync: SyncOptions,
    pub alignment: Alignment,
    pub relation: PoseRelation,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RpeOptions {
    pub sync: SyncOptions,
    pub alignment: Alignment,
    pub relation: PoseRelation,
    pub delta: f64,
    pub delta_unit: DeltaUnit,
    /// Use every pair `(i, j)` at distance `delta`, not only consecutive ones.
    pub all_pairs: bool,
    /// Choose pairs on the reference's poses instead of the estimate's.
    pub pairs_from_reference: bool,
    /// Relative tolerance on `delta` in metres for `all_pairs` (evo's `rel_delta_tol`).
    pub rel_delta_tol: f64,
}

impl Default for RpeOptions {
    fn default() -> Self {
        RpeOptions {
            sync: SyncOptions::default(),
            alignment: Alignment::None,
            relation: PoseRelation::TranslationPart,
            delta: 1.0,
            delta_unit: DeltaUnit::Frames,
            all_pairs: false,
            pairs_from_reference: false,
            rel_delta_tol: 0.1,
        }
    }
}

/// The outcome of one evaluation.
#[derive(Debug, Clone)]
pub struct EvalResult {
    pub metric: Metric,
    pub relation: PoseRelation,
    pub alignment: Alignment,
    /// What the alignment applied to the estimate.
    pub transform: Sim3,
    pub stats: Statistics,
    /// One error per associated pose (APE) or per pose pair (RPE).
    pub errors: Vec<f64>,
    /// The timestamp each error belongs to (for RPE: the second pose of the pair, as evo plots).
    pub error_stamps: Vec<f64>,
    /// The associated reference.
    pub reference: Trajectory,
    /// The associated and aligned estimate.
    pub estimate: Trajectory,
    /// Pose pairs (RPE only).
    pub id_pairs: Vec<(usize, usize)>,
    /// The RPE delta description, e.g. "delta = 1 (frames) using consecutive pairs".
    pub delta_description: Option<String>,
}

impl EvalResult {
    /// What `pairs` means in the JSON output: associated poses (APE), pose pairs (RPE).
    pub fn pairs(&self) -> usize {
        self.errors.len()
    }

    /// evo's title, e.g. "APE w.r.t. translation part (m)".
    pub fn title(&self) -> String {
        let m = match self.metric {
            Metric::Ape => "APE",
            Metric::Rpe => "RPE",
        };
        format!("{m} w.r.t. {} ({})", self.relation.name(), self.relation.unit())
    }
}

fn synced_and_aligned(
    reference: &Trajectory,
    estimate: &Trajectory,
    sync: &SyncOptions,
    alignment: Alignment,
) -> Result<(Trajectory, Trajectory, Sim3), EvalError> {
    if sync.max_diff.is_nan() || sync.max_diff < 0.0 || !sync.offset.is_finite() {
        return Err(EvalError::InvalidOption(format!(
            "t_max_diff must be >= 0 and t_offset finite (got {}, {})",
            sync.max_diff, sync.offset
        )));
    }
    let (reference, estimate) = associate_trajectories(reference, estimate, sync)?;
    let (estimate, transform) = align_trajectory(&estimate, &reference, alignment)?;
    Ok((reference, estimate, transform))
}

/// Absolute pose error.
pub fn ape(reference: &Trajectory, estimate: &Trajectory, opts: &ApeOptions) -> Result<EvalResult, EvalError> {
    let (reference, estimate, transform) = synced_and_aligned(reference, estimate, &opts.sync, opts.alignment)?;
    let errors: Vec<f64> = match opts.relation {
        PoseRelation::TranslationPart => reference
            .poses
            .iter()
            .zip(&estimate.poses)
            .map(|(r, e)| (e.translation.vector - r.translation.vector).norm())
            .collect(),
        relation => reference
            .poses
            .iter()
            .zip(&estimate.poses)
            .map(|(r, e)| relation.error_of(&(e.inverse() * r)))
            .collect(),
    };
    Ok(EvalResult {
        metric: Metric::Ape,
        relation: opts.relation,
        alignment: opts.alignment,
        transform,
        stats: Statistics::from_errors(&errors),
        error_stamps: reference.stamps.clone(),
        errors,
        reference,
        estimate,
        id_pairs: Vec::new(),
        delta_description: None,
    })
}

/// evo's `filters.filter_pairs_by_index`.
pub fn pairs_by_index(n: usize, delta: usize, all_pairs: bool) -> Vec<(usize, usize)> {
    if all_pairs {
        (0..n).filter(|i| i + delta < n).map(|i| (i, i + delta)).collect()
    } else {
        let ids: Vec<usize> = (0..n).step_by(delta).collect();
        ids.windows(2).map(|w| (w[0], w[1])).collect()
    }
}

/// evo's `filters.filter_pairs_by_path`.
pub fn pairs_by_path(poses: &[Se3], delta: f64, tol: f64, all_pairs: bool) -> Vec<(usize, usize)> {
    if poses.is_empty() {
        return Vec::new();
    }
    if all_pairs {
        // Accumulated distances, then for each i the j > i whose path distance is nearest delta.
        let mut dist = vec![0.0f64; poses.len()];
        for k in 1..poses.len() {
            dist[k] = dist[k - 1] + (poses[k].translation.vector - poses[k - 1].translation.vector).norm();
        }
        let mut pairs = Vec::new();
        for i in 0..poses.len() - 1 {
            let mut best = i + 1;
            let mut best_err = f64::INFINITY;
            for (j, d) in dist.iter().enumerate().skip(i + 1) {
                let err = ((d - dist[i]) - delta).abs();
                if err < best_err {
                    best_err = err;
                    best = j;
                }
            }
            if best_err <= tol {
                pairs.push((i, best));
            }
        }
        pairs
    } else {
        let mut ids = vec![0usize];
        let mut current = 0.0f64;
        for i in 1..poses.len() {
            current += (poses[i].translation.vector - poses[i - 1].translation.vector).norm();
            if current >= delta {
                ids.push(i);
                current = 0.0;
            }
        }
        ids.windows(2).map(|w| (w[0], w[1])).collect()
    }
}

/// Relative pose error.
pub fn rpe(reference: &Trajectory, estimate: &Trajectory, opts: &RpeOptions) -> Result<EvalResult, EvalError> {
    let (reference, estimate, transform) = synced_and_aligned(reference, estimate, &opts.sync, opts.alignment)?;
    let pair_source = if opts.pairs_from_reference {
        &reference
    } else {
        &estimate
    };
    let id_pairs = match opts.delta_unit {
        DeltaUnit::Frames => {
            if !opts.delta.is_finite() || opts.delta < 1.0 || opts.delta.fract() != 0.0 {
                return Err(EvalError::InvalidOption(format!(
                    "delta in frames must be a positive integer, got {}",
                    opts.delta
                )));
            }
            pairs_by_index(pair_source.len(), opts.delta as usize, opts.all_pairs)
        }
        DeltaUnit::Meters => {
            if !opts.delta.is_finite() || opts.delta <= 0.0 {
                return Err(EvalError::InvalidOption(format!(
                    "delta in metres must be positive, got {}",
                    opts.delta
                )));
            }
            pairs_by_path(
                &pair_source.poses,
                opts.delta,
                opts.delta * opts.rel_delta_tol,
                opts.all_pairs,
            )
        }
    };
    if id_pairs.is_empty() {
        return Err(EvalError::NoPairs {
            delta: opts.delta,
            unit: opts.delta_unit.name(),
        });
    }
    let errors: Vec<f64> = id_pairs
        .iter()
        .map(|&(i, j)| {
            let q = reference.poses[i].inverse() * reference.poses[j];
            let p = estimate.poses[i].inverse() * estimate.poses[j];
            opts.relation.error_of(&(q.inverse() * p))
        })
        .collect();
    let delta_description = format!(
        "delta = {} ({}) using {} pairs",
        opts.delta,
        opts.delta_unit.name(),
        if opts.all_pairs { "all" } else { "consecutive" }
    );
    Ok(EvalResult {
        metric: Metric::Rpe,
        relation: opts.relation,
        alignment: opts.alignment,
        transform,
        stats: Statistics::from_errors(&errors),
        error_stamps: id_pairs.iter().map(|&(_, j)| reference.stamps[j]).collect(),
        errors,
        reference,
        estimate,
        id_pairs,
        delta_description: Some(delta_description),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn straight_line(n: usize, step: f64) -> Trajectory {
        Trajectory::new(
            (0..n).map(|i| i as f64 * 0.1).collect(),
            (0..n)
                .map(|i| Se3::from_parts(Translation3::new(i as f64 * step, 0.0, 0.0), UnitQuaternion::identity()))
                .collect(),
        )
    }

    #[test]
    fn identical_trajectories_have_zero_error() {
        let t = straight_line(10, 0.1);
        let r = ape(&t, &t, &ApeOptions::default()).unwrap();
        assert_eq!(r.stats.max, 0.0);
        assert_eq!(r.pairs(), 10);
        let r = rpe(&t, &t, &RpeOptions::default()).unwrap();
        assert_eq!(r.pairs(), 9);
        assert!(r.stats.max < 1e-15);
    }

    #[test]
    fn a_rigidly_moved_estimate_aligns_to_zero() {
        let mut reference = straight_line(20, 0.1);
        for (k, p) in reference.poses.iter_mut().enumerate() {
            // Bend the path so the alignment is well posed, and turn the camera along it.
            p.translation.vector.y = (k as f64 * 0.3).sin();
            p.rotation = UnitQuaternion::from_euler_angles(0.0, 0.05 * k as f64, 0.0);
        }
        let offset = Se3::from_parts(
            Translation3::new(1.0, 2.0, 3.0),
            UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
        );
        let mut est = reference.clone();
        for p in &mut est.poses {
            *p = offset * *p;
        }
        let unaligned = ape(&reference, &est, &ApeOptions::default()).unwrap();
        assert!(unaligned.stats.rmse > 1.0);
        let aligned = ape(
            &reference,
            &est,
            &ApeOptions {
                alignment: Alignment::Se3,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(aligned.stats.rmse < 1e-12, "{}", aligned.stats.rmse);
        let angle = ape(
            &reference,
            &est,
            &ApeOptions {
                alignment: Alignment::Se3,
                relation: PoseRelation::RotationAngleDeg,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(angle.stats.max < 1e-9);
        // RPE is invariant to a rigid offset even without alignment.
        let r = rpe(&reference, &est, &RpeOptions::default()).unwrap();
        assert!(r.stats.max < 1e-12);
    }

    #[test]
    fn path_pairs_follow_evo() {
        let t = straight_line(11, 0.25);
        // Path reaches >= 1 m every 4 poses: ids 0, 4, 8.
        assert_eq!(pairs_by_path(&t.poses, 1.0, 0.0, false), vec![(0, 4), (4, 8)]);
        assert_eq!(pairs_by_path(&t.poses, 1.0, 0.1, true).len(), 7);
        assert_eq!(pairs_by_index(10, 3, false), vec![(0, 3), (3, 6), (6, 9)]);
        assert_eq!(pairs_by_index(5, 2, true), vec![(0, 2), (1, 3), (2, 4)]);
    }

    #[test]
    fn bad_deltas_are_errors() {
        let t = straight_line(5, 0.1);
        let e = rpe(
            &t,
            &t,
            &RpeOptions {
                delta: 0.5,
                ..Default::default()
            },
        )
        .unwrap_err();
        assert!(matches!(e, EvalError::InvalidOption(_)));
        let e = rpe(
            &t,
            &t,
            &RpeOptions {
                delta: 10.0,
                ..Default::default()
            },
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "delta = 10 (frames) produced an empty index list - try lower values"
        );
    }
}

//! Association of two trajectories by nearest timestamp, as evo's `sync.associate_trajectories`
//! (`--t_max_diff`, `--t_offset`).
//!
//! evo starts from the trajectory with fewer poses (the reference when both have as many) and,
//! for each of its stamps, takes the nearest stamp of the other one (ties to the earlier), if it
//! is within `max_diff` (inclusive). A stamp of the longer trajectory may be used more than once.
//! The offset is added to the estimate's stamps.

use crate::EvalError;
use gy_io::Trajectory;

/// evo's default `--t_max_diff`.
pub const DEFAULT_T_MAX_DIFF: f64 = 0.01;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyncOptions {
    pub max_diff: f64,
    /// Added to the estimate's timestamps for matching (evo's `--t_offset`).
    pub offset: f64,
}

impl Default for SyncOptions {
    fn default() -> Self {
        SyncOptions {
            max_diff: DEFAULT_T_MAX_DIFF,
            offset: 0.0,
        }
    }
}

/// evo's `matching_time_indices` for sorted `stamps_2` (our trajectories always are): the
/// binary-search branch, with its exact tie and bound rules.
pub fn matching_time_indices(
    stamps_1: &[f64],
    stamps_2: &[f64],
    max_diff: f64,
    offset_2: f64,
) -> (Vec<usize>, Vec<usize>) {
    let s2: Vec<f64> = stamps_2.iter().map(|s| s + offset_2).collect();
    let mut idx_1 = Vec::new();
    let mut idx_2 = Vec::new();
    let (Some(&first), Some(&last)) = (s2.first(), s2.last()) else {
        return (idx_1, idx_2);
    };
    for (i1, &stamp) in stamps_1.iter().enumerate() {
        if stamp < first - max_diff || stamp > last + max_diff {
            continue;
        }
        // np.searchsorted(side="right"), clamped to the last index.
        let mut i2 = s2.partition_point(|&s| s <= stamp);
        if i2 >= s2.len() {
            i2 = s2.len() - 1;
        }
        let diff_ub = s2[i2] - stamp;
        let diff_lb = if i2 > 0 { stamp - s2[i2 - 1] } else { f64::INFINITY };
        let best = if diff_ub <= max_diff && diff_ub < diff_lb {
            i2
        } else if diff_lb <= max_diff && diff_lb <= diff_ub {
            i2 - 1
        } else {
            continue;
        };
        idx_1.push(i1);
        idx_2.push(best);
    }
    (idx_1, idx_2)
}

/// Synchronise `reference` and `estimate`: both returned with the same number of poses.
pub fn associate_trajectories(
    reference: &Trajectory,
    estimate: &Trajectory,
    opts: &SyncOptions,
) -> Result<(Trajectory, Trajectory), EvalError> {
    let second_longer = estimate.len() > reference.len();
    let (short, long) = if second_longer {
        (reference, estimate)
    } else {
        (estimate, reference)
    };
    let offset = if second_longer { opts.offset } else { -opts.offset };
    let (ids_short, ids_long) = matching_time_indices(&short.stamps, &long.stamps, opts.max_diff, offset);
    if ids_short.is_empty() {
        return Err(EvalError::NoMatches {
            max_diff: opts.max_diff,
            offset: opts.offset,
        });
    }
    let short = short.select(&ids_short);
    let long = long.select(&ids_long);
    Ok(if second_longer { (short, long) } else { (long, short) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_within_bound_with_evo_tie_rules() {
        let s2 = [1.0, 2.0, 3.0];
        // 1.5 is equidistant: evo takes the lower one (diff_lb <= diff_ub).
        assert_eq!(matching_time_indices(&[1.5], &s2, 0.5, 0.0), (vec![0], vec![0]));
        // Bound is inclusive.
        assert_eq!(matching_time_indices(&[3.5], &s2, 0.5, 0.0), (vec![0], vec![2]));
        assert_eq!(matching_time_indices(&[3.51, 0.4], &s2, 0.5, 0.0), (vec![], vec![]));
        // The same long stamp may serve several short stamps.
        assert_eq!(
            matching_time_indices(&[1.9, 2.1], &s2, 0.2, 0.0),
            (vec![0, 1], vec![1, 1])
        );
        // Offset shifts the second list.
        assert_eq!(matching_time_indices(&[11.0], &s2, 0.01, 10.0), (vec![0], vec![0]));
    }
}

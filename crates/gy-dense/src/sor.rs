//! Statistical outlier removal with pcl::StatisticalOutlierRemoval's semantics: each point's
//! mean distance to its `mean_k` nearest neighbours (itself excluded), then every point whose
//! mean distance exceeds mean + std_mul * stddev of all of them is removed (stddev with n - 1).
//! Neighbours come from kiddo's exact k-d tree; the per-point searches run in parallel and
//! give the same result in any order.

use std::num::NonZero;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use crate::cloud::PointCloud;
use crate::error::{DenseError, Result};

/// The indices of the points that `mean_k`/`std_mul` statistical outlier removal keeps, and
/// the mean-distance threshold it used. Non-finite points are never kept (PCL keeps them
/// with distance 0; a NaN point is of no use in a map).
pub fn sor_inliers(cloud: &PointCloud, mean_k: usize, std_mul: f64) -> Result<(Vec<usize>, f64)> {
    if mean_k == 0 {
        return Err(DenseError::Invalid(
            "statistical outlier removal: mean_k must be >= 1".into(),
        ));
    }
    if !std_mul.is_finite() {
        return Err(DenseError::Invalid(format!(
            "statistical outlier removal: std_mul {std_mul} is not finite"
        )));
    }
    let finite: Vec<usize> = (0..cloud.len())
        .filter(|&i| cloud.points[i].iter().all(|v| v.is_finite()))
        .collect();
    if finite.len() < 2 {
        return Err(DenseError::Invalid(format!(
            "statistical outlier removal needs at least 2 finite points, the cloud has {}",
            finite.len()
        )));
    }
    let points: Vec<[f32; 3]> = finite.iter().map(|&i| cloud.points[i]).collect();
    let tree: ImmutableKdTree<f32, 3> =
        ImmutableKdTree::new_from_slice(&points).map_err(|e| DenseError::Invalid(format!("k-d tree: {e:?}")))?;
    let k = NonZero::new(mean_k + 1).expect("mean_k + 1 > 0");
    // One more neighbour than mean_k: the query point finds itself first.
    let distances: Vec<f32> = points
        .par_iter()
        .map(|p| {
            let nn = tree.query(p).nearest_n::<SquaredEuclidean<f32>>(k).execute();
            let sum: f64 = nn.iter().skip(1).map(|r| (r.distance as f64).sqrt()).sum();
            (sum / (nn.len() - 1) as f64) as f32
        })
        .collect();
    // PCL squares in f32 and sums in f64.
    let (mut sum, mut sq_sum) = (0f64, 0f64);
    for &d in &distances {
        sum += d as f64;
        sq_sum += (d * d) as f64;
    }
    let n = distances.len() as f64;
    let mean = sum / n;
    let variance = (sq_sum - sum * sum / n) / (n - 1.0);
    let threshold = mean + std_mul * variance.sqrt();
    let keep = finite
        .iter()
        .zip(&distances)
        .filter(|(_, &d)| d as f64 <= threshold)
        .map(|(&i, _)| i)
        .collect();
    Ok((keep, threshold))
}

/// `cloud` without its statistical outliers.
pub fn statistical_outlier_removal(cloud: &PointCloud, mean_k: usize, std_mul: f64) -> Result<PointCloud> {
    let (keep, _) = sor_inliers(cloud, mean_k, std_mul)?;
    Ok(cloud.select(&keep))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn removes_isolated_points_from_a_plane() {
        let mut points = Vec::new();
        for i in 0..30 {
            for j in 0..30 {
                points.push([i as f32 * 0.01, j as f32 * 0.01, 0.0]);
            }
        }
        points.push([0.15, 0.15, 1.0]);
        points.push([5.0, 5.0, 5.0]);
        points.push([f32::NAN, 0.0, 0.0]);
        let cloud = PointCloud::from_points(points);
        let (keep, threshold) = sor_inliers(&cloud, 8, 1.0).unwrap();
        // The far point inflates the spread; the threshold still falls below the near outlier.
        assert!(threshold > 0.01 && threshold < 1.0, "{threshold}");
        assert_eq!(keep.len(), 900);
        assert!(keep.iter().all(|&i| i < 900));
        assert!(sor_inliers(&PointCloud::new(), 8, 1.0).is_err());
        assert!(sor_inliers(&cloud, 0, 1.0).is_err());
    }
}

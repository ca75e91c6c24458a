//! Cloud accuracy against a reference surface: each point's distance to the nearest point of
//! a densely sampled reference (the simulator's `scene_static.pcd`, or a laser scan).

use std::num::NonZero;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use crate::cloud::PointCloud;
use crate::error::{DenseError, Result};

/// The distance (m) from every finite point of `cloud` to the nearest finite point of
/// `reference`, in `cloud`'s order (non-finite points are skipped).
pub fn nearest_distances(cloud: &PointCloud, reference: &PointCloud) -> Result<Vec<f32>> {
    let reference: Vec<[f32; 3]> = reference
        .points
        .iter()
        .copied()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .collect();
    if reference.is_empty() {
        return Err(DenseError::Invalid("the reference cloud has no finite points".into()));
    }
    let tree: ImmutableKdTree<f32, 3> =
        ImmutableKdTree::new_from_slice(&reference).map_err(|e| DenseError::Invalid(format!("k-d tree: {e:?}")))?;
    let one = NonZero::new(1).expect("1 > 0");
    Ok(cloud
        .points
        .par_iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .map(|p| {
            let nn = tree.query(p).nearest_n::<SquaredEuclidean<f32>>(one).execute();
            nn.first().map_or(f32::INFINITY, |r| r.distance.sqrt())
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances_to_a_sampled_plane() {
        let mut reference = PointCloud::new();
        for i in 0..50 {
            for j in 0..50 {
                reference.points.push([i as f32 * 0.02, j as f32 * 0.02, 0.0]);
            }
        }
        let cloud = PointCloud::from_points(vec![[0.5, 0.5, 0.03], [0.2, 0.2, -0.1], [f32::NAN, 0.0, 0.0]]);
        let d = nearest_distances(&cloud, &reference).unwrap();
        assert_eq!(d.len(), 2);
        assert!((d[0] - 0.03).abs() < 1e-6 && (d[1] - 0.1).abs() < 1e-6, "{d:?}");
        assert!(nearest_distances(&cloud, &PointCloud::new()).is_err());
    }
}

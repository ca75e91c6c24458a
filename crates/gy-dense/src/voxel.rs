//! Voxel grid down-sampling with pcl::VoxelGrid's semantics: voxel (i, j, k) =
//! floor(p * (1 / leaf)) in f32 as PCL computes it, voxels visited in PCL's linear index
//! order, one output point per occupied voxel at the centroid of its points (colours averaged
//! per channel and truncated, as PCL's downsample_all_data does).

use crate::cloud::PointCloud;
use crate::error::{DenseError, Result};

/// Down-sample `cloud` to one point per `leaf`-sized voxel (non-finite points are dropped).
pub fn voxel_grid(cloud: &PointCloud, leaf: [f32; 3]) -> Result<PointCloud> {
    if leaf.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
        return Err(DenseError::Invalid(format!(
            "voxel leaf size {leaf:?}: every side must be > 0"
        )));
    }
    let inverse = leaf.map(|l| 1.0f32 / l);
    let Some((lo, hi)) = cloud.bounds() else {
        return Ok(PointCloud {
            points: Vec::new(),
            colors: cloud.colors.as_ref().map(|_| Vec::new()),
        });
    };
    // PCL refuses grids whose linear index would overflow an i32.
    let cells: Vec<i64> = (0..3).map(|k| ((hi[k] - lo[k]) * inverse[k]) as i64 + 1).collect();
    if cells[0].saturating_mul(cells[1]).saturating_mul(cells[2]) > i32::MAX as i64 {
        return Err(DenseError::Invalid(format!(
            "voxel leaf size {leaf:?} is too small for a cloud of extent {:?}: the voxel index would overflow",
            [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]]
        )));
    }
    let min_b: [i32; 3] = std::array::from_fn(|k| (lo[k] * inverse[k]).floor() as i32);
    let max_b: [i32; 3] = std::array::from_fn(|k| (hi[k] * inverse[k]).floor() as i32);
    let div = [max_b[0] - min_b[0] + 1, max_b[1] - min_b[1] + 1];
    let mul = [1i64, div[0] as i64, div[0] as i64 * div[1] as i64];
    let mut order: Vec<(u32, u32)> = cloud
        .points
        .iter()
        .enumerate()
        .filter(|(_, p)| p.iter().all(|v| v.is_finite()))
        .map(|(i, p)| {
            let ijk: [i64; 3] = std::array::from_fn(|k| ((p[k] * inverse[k]).floor() - min_b[k] as f32) as i64);
            ((ijk[0] * mul[0] + ijk[1] * mul[1] + ijk[2] * mul[2]) as u32, i as u32)
        })
        .collect();
    order.sort_unstable();
    let mut out = PointCloud {
        points: Vec::new(),
        colors: cloud.colors.as_ref().map(|_| Vec::new()),
    };
    let mut start = 0;
    while start < order.len() {
        let mut end = start + 1;
        while end < order.len() && order[end].0 == order[start].0 {
            end += 1;
        }
        let n = (end - start) as f32;
        let mut sum = [0f32; 3];
        let mut color = [0f32; 3];
        for &(_, i) in &order[start..end] {
            let p = cloud.points[i as usize];
            let c = cloud.color(i as usize);
            for k in 0..3 {
                sum[k] += p[k];
                color[k] += c[k] as f32;
            }
        }
        out.push(sum.map(|s| s / n), color.map(|c| (c / n) as u8));
        start = end;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_centroid_per_voxel() {
        let cloud = PointCloud {
            points: vec![
                [0.01, 0.01, 0.01],
                [0.03, 0.05, 0.07],
                [0.15, 0.0, 0.0],
                [f32::NAN, 0.0, 0.0],
            ],
            colors: Some(vec![[10, 20, 30], [21, 40, 60], [0, 0, 0], [1, 1, 1]]),
        };
        let out = voxel_grid(&cloud, [0.1; 3]).unwrap();
        assert_eq!(out.len(), 2);
        assert!((out.points[0][0] - 0.02).abs() < 1e-6 && (out.points[0][2] - 0.04).abs() < 1e-6);
        assert_eq!(out.color(0), [15, 30, 45]);
        assert_eq!(out.points[1], [0.15, 0.0, 0.0]);
        assert!(voxel_grid(&cloud, [0.0, 0.1, 0.1]).is_err());
        let far = PointCloud::from_points(vec![[0.0; 3], [1000.0, 1000.0, 1000.0]]);
        assert!(voxel_grid(&far, [1e-3; 3]).is_err());
    }
}

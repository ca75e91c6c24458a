//! A point cloud: positions with optional colours, kept as two parallel vectors so that the
//! k-d tree and the voxel grid work on plain `[f32; 3]` slices.

use gy_geom::Se3;

#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    pub points: Vec<[f32; 3]>,
    /// One colour per point, or none for an uncoloured cloud.
    pub colors: Option<Vec<[u8; 3]>>,
}

impl PointCloud {
    pub fn new() -> PointCloud {
        PointCloud::default()
    }

    pub fn colored() -> PointCloud {
        PointCloud {
            points: Vec::new(),
            colors: Some(Vec::new()),
        }
    }

    pub fn from_points(points: Vec<[f32; 3]>) -> PointCloud {
        PointCloud { points, colors: None }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Append a point; its colour is kept when the cloud is coloured.
    pub fn push(&mut self, p: [f32; 3], color: [u8; 3]) {
        self.points.push(p);
        if let Some(c) = &mut self.colors {
            c.push(color);
        }
    }

    pub fn color(&self, i: usize) -> [u8; 3] {
        self.colors.as_ref().map_or([255, 255, 255], |c| c[i])
    }

    /// Append all of `other`'s points (colours white where `other` has none).
    pub fn extend(&mut self, other: &PointCloud) {
        let start = self.points.len();
        self.points.extend_from_slice(&other.points);
        if let Some(c) = &mut self.colors {
            match &other.colors {
                Some(oc) => c.extend_from_slice(oc),
                None => c.resize(start + other.len(), [255, 255, 255]),
            }
        }
    }

    /// The points at `indices`, in that order.
    pub fn select(&self, indices: &[usize]) -> PointCloud {
        PointCloud {
            points: indices.iter().map(|&i| self.points[i]).collect(),
            colors: self.colors.as_ref().map(|c| indices.iter().map(|&i| c[i]).collect()),
        }
    }

    /// Points with a non-finite coordinate removed (PCL's removeNaNFromPointCloud).
    pub fn finite(&self) -> PointCloud {
        let keep: Vec<usize> = (0..self.len())
            .filter(|&i| self.points[i].iter().all(|v| v.is_finite()))
            .collect();
        if keep.len() == self.len() {
            return self.clone();
        }
        self.select(&keep)
    }

    /// This cloud with every point moved by `pose` (computed in f64).
    pub fn transformed(&self, pose: &Se3) -> PointCloud {
        PointCloud {
            points: self.points.iter().map(|p| transform(pose, p)).collect(),
            colors: self.colors.clone(),
        }
    }

    /// Axis-aligned bounds of the finite points, or `None` when there are none.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        let mut any = false;
        for p in &self.points {
            if p.iter().all(|v| v.is_finite()) {
                any = true;
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
        }
        any.then_some((lo, hi))
    }
}

pub fn transform(pose: &Se3, p: &[f32; 3]) -> [f32; 3] {
    let q = pose * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    [q.x as f32, q.y as f32, q.z as f32]
}

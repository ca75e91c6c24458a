//! What a frame's ground truth says about its objects: YOLO labels around exactly the visible
//! pixels of each instance, and how occluded and truncated each labelled instance is.

use crate::mesh::Triangle;
use crate::sequence::World;
use gy_geom::PinholeCamera;

/// Instances with fewer visible pixels get no label (a few pixels are not detectable).
pub const MIN_LABEL_PIXELS: usize = 30;

impl World {
    /// YOLO labels of the visible instances of `mask`: `(class, cx, cy, w, h)`, normalised,
    /// boxes around exactly the visible pixels (so clipped and occlusion-aware).
    pub fn labels(&self, mask: &[u16], width: usize, height: usize) -> Vec<(u8, f64, f64, f64, f64)> {
        self.labelled_instances(mask, width, height)
            .iter()
            .map(|b| b.yolo(width, height))
            .collect()
    }

    /// The instances of `mask` that get a label ([`World::labels`], same order): pixel box and
    /// visible pixel count.
    pub fn labelled_instances(&self, mask: &[u16], width: usize, height: usize) -> Vec<LabelledInstance> {
        let n = self.scene.instances.len() + 1;
        let mut bbox = vec![(usize::MAX, usize::MAX, 0usize, 0usize, 0usize); n];
        for y in 0..height {
            for x in 0..width {
                let id = mask[y * width + x] as usize;
                if id == 0 {
                    continue;
                }
                let b = &mut bbox[id];
                b.0 = b.0.min(x);
                b.1 = b.1.min(y);
                b.2 = b.2.max(x);
                b.3 = b.3.max(y);
                b.4 += 1;
            }
        }
        self.scene
            .instances
            .iter()
            .filter_map(|inst| {
                let (x0, y0, x1, y1, visible) = bbox[inst.id as usize];
                (visible >= MIN_LABEL_PIXELS).then_some(LabelledInstance {
                    id: inst.id,
                    class: inst.class,
                    x0,
                    y0,
                    x1,
                    y1,
                    visible,
                })
            })
            .collect()
    }

    /// How much of each of `instances` (the [`World::labelled_instances`] of the frame rendered
    /// at time `t` from `pose`) is seen. The instance is rendered alone, with nothing in front
    /// of it, by a camera with the same focal lengths and a field three times as wide and high,
    /// centred on the image: it covers `silhouette` pixels of the image, of which `visible` were
    /// seen, and `projected` in the whole wider field. `visible / silhouette` is occlusion alone
    /// (the image border clips both counts alike), `silhouette / projected` truncation by the
    /// border (a person closer than the wider field can hold counts as less truncated than it
    /// is). They are what benchmarks bin detection results by, as KITTI's occlusion and
    /// truncation levels.
    pub fn visibility(&self, t: f64, pose: &gy_geom::Se3, instances: &[LabelledInstance]) -> Vec<Visibility> {
        let cam = &self.camera;
        let (width, height) = (cam.width as usize, cam.height as usize);
        let wide = PinholeCamera {
            width: cam.width * 3,
            height: cam.height * 3,
            cx: cam.cx + cam.width as f64,
            cy: cam.cy + cam.height as f64,
            ..*cam
        };
        // Each instance's triangles, gathered in one pass over the scene and the agents.
        let dynamic = self.dynamic_mesh(t);
        let mut alone: Vec<Vec<Triangle>> = vec![Vec::new(); instances.len()];
        for tri in self.scene.mesh.triangles.iter().chain(&dynamic.triangles) {
            if let Some(k) = instances.iter().position(|b| b.id == tri.instance) {
                alone[k].push(*tri);
            }
        }
        instances
            .iter()
            .zip(&alone)
            .map(|(b, tris)| {
                let g = crate::raster::rasterize(tris, pose, &wide, crate::render::NEAR);
                let (mut projected, mut silhouette) = (0, 0);
                for (i, &tri) in g.triangle.iter().enumerate() {
                    if tri == crate::raster::NO_TRIANGLE {
                        continue;
                    }
                    projected += 1;
                    let (x, y) = (i % g.width, i / g.width);
                    silhouette += usize::from((width..2 * width).contains(&x) && (height..2 * height).contains(&y));
                }
                // The alone rendering covers every visible pixel; max() only guards the shares
                // against a rasteriser tie at an edge shared with another object.
                let silhouette = silhouette.max(b.visible);
                Visibility {
                    class: b.class,
                    visible: b.visible,
                    silhouette,
                    projected: projected.max(silhouette),
                }
            })
            .collect()
    }
}

/// A labelled instance of a frame: its box (inclusive pixel bounds) and visible pixel count.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LabelledInstance {
    pub id: u16,
    pub class: u8,
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
    pub visible: usize,
}

impl LabelledInstance {
    /// The YOLO label `(class, cx, cy, w, h)` of the box in a `width` x `height` image,
    /// normalised.
    pub fn yolo(&self, width: usize, height: usize) -> (u8, f64, f64, f64, f64) {
        let (w, h) = (width as f64, height as f64);
        (
            self.class,
            (self.x0 + self.x1 + 1) as f64 / 2.0 / w,
            (self.y0 + self.y1 + 1) as f64 / 2.0 / h,
            (self.x1 + 1 - self.x0) as f64 / w,
            (self.y1 + 1 - self.y0) as f64 / h,
        )
    }
}

/// Pixel counts of a labelled instance ([`World::visibility`]): seen, unoccluded in the image,
/// unoccluded in a field three times as wide and high.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Visibility {
    pub class: u8,
    pub visible: usize,
    pub silhouette: usize,
    pub projected: usize,
}

impl Visibility {
    /// The visible share of the unoccluded silhouette in the image, in (0, 1]: occlusion.
    pub fn share(&self) -> f64 {
        self.visible as f64 / self.silhouette.max(1) as f64
    }

    /// The share of the object's projection inside the image, in (0, 1]: truncation.
    pub fn in_frame(&self) -> f64 {
        self.silhouette as f64 / self.projected.max(1) as f64
    }
}

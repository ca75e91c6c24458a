//! A z-buffer triangle rasteriser: for each pixel (centres at integer coordinates, OpenCV's
//! convention) the nearest triangle and its camera depth. Shading happens afterwards, once
//! per pixel (deferred), in `render`.
//!
//! Written here because the job is small and exact: perspective-correct depth from
//! interpolated 1/z, near-plane clipping, back-face culling; no GPU or graphics crate needed.

use crate::mesh::Triangle;
use gy_geom::{PinholeCamera, Se3};

/// Nearest depth stored for no surface.
pub const NO_DEPTH: f32 = f32::INFINITY;
/// Triangle index stored for no surface.
pub const NO_TRIANGLE: u32 = u32::MAX;

pub struct GBuffer {
    pub width: usize,
    pub height: usize,
    /// Camera z (metres) of the nearest surface, [`NO_DEPTH`] where none.
    pub depth: Vec<f32>,
    /// Index of that surface's triangle, [`NO_TRIANGLE`] where none.
    pub triangle: Vec<u32>,
}

/// World-to-camera transform in f32 for the inner loops.
struct View {
    r: [[f32; 3]; 3],
    t: [f32; 3],
}

impl View {
    fn new(pose_wc: &Se3) -> Self {
        let inv = pose_wc.inverse();
        let m = inv.rotation.to_rotation_matrix();
        let m = m.matrix();
        View {
            r: std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)] as f32)),
            t: std::array::from_fn(|i| inv.translation.vector[i] as f32),
        }
    }

    #[inline]
    fn apply(&self, p: &gy_geom::Vec3) -> [f32; 3] {
        let p = [p.x as f32, p.y as f32, p.z as f32];
        std::array::from_fn(|i| self.r[i][0] * p[0] + self.r[i][1] * p[1] + self.r[i][2] * p[2] + self.t[i])
    }

    #[inline]
    fn rotate(&self, n: &gy_geom::Vec3) -> [f32; 3] {
        let n = [n.x as f32, n.y as f32, n.z as f32];
        std::array::from_fn(|i| self.r[i][0] * n[0] + self.r[i][1] * n[1] + self.r[i][2] * n[2])
    }
}

/// Clip a polygon (camera coordinates) against `z >= near` (Sutherland-Hodgman, one plane).
fn clip_near(poly: &[[f32; 3]], near: f32, out: &mut Vec<[f32; 3]>) {
    out.clear();
    for i in 0..poly.len() {
        let a = poly[i];
        let b = poly[(i + 1) % poly.len()];
        let (ina, inb) = (a[2] >= near, b[2] >= near);
        if ina {
            out.push(a);
        }
        if ina != inb {
            let t = (near - a[2]) / (b[2] - a[2]);
            out.push(std::array::from_fn(|k| a[k] + t * (b[k] - a[k])));
        }
    }
}

/// Rasterise `triangles` seen from camera-to-world pose `pose_wc`.
pub fn rasterize(triangles: &[Triangle], pose_wc: &Se3, cam: &PinholeCamera, near: f32) -> GBuffer {
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut g = GBuffer {
        width: w,
        height: h,
        depth: vec![NO_DEPTH; w * h],
        triangle: vec![NO_TRIANGLE; w * h],
    };
    let view = View::new(pose_wc);
    let (fx, fy, cx, cy) = (cam.fx as f32, cam.fy as f32, cam.cx as f32, cam.cy as f32);
    let mut clipped = Vec::with_capacity(8);
    for (index, tri) in triangles.iter().enumerate() {
        let pc = [view.apply(&tri.v[0]), view.apply(&tri.v[1]), view.apply(&tri.v[2])];
        // Back faces (and faces seen edge-on) are culled: every mesh here is closed or one-sided.
        let n = view.rotate(&tri.normal);
        if n[0] * pc[0][0] + n[1] * pc[0][1] + n[2] * pc[0][2] >= 0.0 {
            continue;
        }
        if pc.iter().all(|p| p[2] < near) {
            continue;
        }
        let poly: &[[f32; 3]] = if pc.iter().all(|p| p[2] >= near) {
            &pc
        } else {
            clip_near(&pc, near, &mut clipped);
            &clipped
        };
        // Fan-triangulate the (clipped) polygon.
        for k in 1..poly.len().saturating_sub(1) {
            raster_triangle(&mut g, [poly[0], poly[k], poly[k + 1]], (fx, fy, cx, cy), index as u32);
        }
    }
    g
}

fn raster_triangle(g: &mut GBuffer, p: [[f32; 3]; 3], (fx, fy, cx, cy): (f32, f32, f32, f32), index: u32) {
    let s: [[f32; 3]; 3] = std::array::from_fn(|i| {
        let iz = 1.0 / p[i][2];
        [fx * p[i][0] * iz + cx, fy * p[i][1] * iz + cy, iz]
    });
    let area = (s[1][0] - s[0][0]) * (s[2][1] - s[0][1]) - (s[1][1] - s[0][1]) * (s[2][0] - s[0][0]);
    if area.abs() < 1e-12 {
        return;
    }
    let (w, h) = (g.width as f32, g.height as f32);
    let xmin = s.iter().map(|v| v[0]).fold(f32::INFINITY, f32::min).ceil().max(0.0);
    let xmax = s
        .iter()
        .map(|v| v[0])
        .fold(f32::NEG_INFINITY, f32::max)
        .floor()
        .min(w - 1.0);
    let ymin = s.iter().map(|v| v[1]).fold(f32::INFINITY, f32::min).ceil().max(0.0);
    let ymax = s
        .iter()
        .map(|v| v[1])
        .fold(f32::NEG_INFINITY, f32::max)
        .floor()
        .min(h - 1.0);
    if xmin > xmax || ymin > ymax {
        return;
    }
    let inv_area = 1.0 / area;
    // Edge function of edge (a, b) at (x, y), normalised so the three sum to 1 inside.
    let edge = |a: usize, b: usize, x: f32, y: f32| {
        ((s[b][0] - s[a][0]) * (y - s[a][1]) - (s[b][1] - s[a][1]) * (x - s[a][0])) * inv_area
    };
    let width = g.width;
    for y in ymin as usize..=ymax as usize {
        let yf = y as f32;
        // Barycentrics at the row start and their steps along x.
        let x0 = xmin;
        let mut b0 = edge(1, 2, x0, yf);
        let mut b1 = edge(2, 0, x0, yf);
        let mut b2 = edge(0, 1, x0, yf);
        let d0 = -(s[2][1] - s[1][1]) * inv_area;
        let d1 = -(s[0][1] - s[2][1]) * inv_area;
        let d2 = -(s[1][1] - s[0][1]) * inv_area;
        let row = y * width;
        for x in xmin as usize..=xmax as usize {
            // A small tolerance closes the cracks between triangles sharing an edge.
            if b0 >= -1e-6 && b1 >= -1e-6 && b2 >= -1e-6 {
                let iz = b0 * s[0][2] + b1 * s[1][2] + b2 * s[2][2];
                let z = 1.0 / iz;
                let i = row + x;
                if z < g.depth[i] {
                    g.depth[i] = z;
                    g.triangle[i] = index;
                }
            }
            b0 += d0;
            b1 += d1;
            b2 += d2;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Mesh;
    use gy_geom::{Distortion, Vec3};
    use nalgebra::{Translation3, UnitQuaternion};

    fn cam() -> PinholeCamera {
        PinholeCamera {
            fx: 500.0,
            fy: 500.0,
            cx: 319.5,
            cy: 239.5,
            width: 640,
            height: 480,
            distortion: Distortion::default(),
        }
    }

    #[test]
    fn a_wall_facing_the_camera_has_exact_depth() {
        // Camera at the origin looking along +z (identity pose); a wall at z = 2 facing it.
        let mut m = Mesh::new();
        m.quad(
            Vec3::new(-5.0, 5.0, 2.0),
            Vec3::new(10.0, 0.0, 0.0),
            Vec3::new(0.0, -10.0, 0.0),
            0,
            0,
        );
        let g = rasterize(&m.triangles, &Se3::identity(), &cam(), 0.05);
        assert!(
            g.depth.iter().all(|&z| (z - 2.0).abs() < 1e-5),
            "every pixel sees the wall at 2 m"
        );
        // Seen from behind, it is culled.
        let behind = Se3::from_parts(
            Translation3::new(0.0, 0.0, 4.0),
            UnitQuaternion::from_euler_angles(0.0, std::f64::consts::PI, 0.0),
        );
        let g = rasterize(&m.triangles, &behind, &cam(), 0.05);
        assert!(g.triangle.iter().all(|&t| t == NO_TRIANGLE));
    }

    #[test]
    fn a_tilted_plane_has_perspective_correct_depth_and_the_nearer_box_wins() {
        let mut m = Mesh::new();
        // Floor-like plane y = 1 (below the camera, y down), extending forward.
        m.quad(
            Vec3::new(-5.0, 1.0, 0.5),
            Vec3::new(10.0, 0.0, 0.0),
            Vec3::new(0.0, 0.0, 20.0),
            0,
            0,
        );
        m.cuboid(&Se3::translation(0.0, 0.0, 3.0), Vec3::new(1.0, 1.0, 1.0), 1, 7);
        let c = cam();
        let g = rasterize(&m.triangles, &Se3::identity(), &c, 0.05);
        for v in [300usize, 400, 470] {
            let i = v * 640 + 100;
            // The ray through pixel (u, v) meets y = 1 at z = fy / (v - cy).
            let expected = 500.0 / (v as f32 - 239.5);
            assert!(
                (g.depth[i] - expected).abs() < 1e-3 * expected,
                "row {v}: {} vs {expected}",
                g.depth[i]
            );
        }
        let centre = 240 * 640 + 320;
        assert!(
            (g.depth[centre] - 2.5).abs() < 1e-4,
            "box front face at z = 2.5: {}",
            g.depth[centre]
        );
        assert_eq!(m.triangles[g.triangle[centre] as usize].instance, 7);
    }

    #[test]
    fn triangles_crossing_the_near_plane_are_clipped() {
        let mut m = Mesh::new();
        m.quad(
            Vec3::new(-1.0, 1.0, -1.0),
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(0.0, 0.0, 10.0),
            0,
            0,
        );
        let g = rasterize(&m.triangles, &Se3::identity(), &cam(), 0.05);
        let seen = g.depth.iter().filter(|z| z.is_finite()).count();
        assert!(seen > 1000);
        assert!(g.depth.iter().filter(|z| z.is_finite()).all(|&z| z >= 0.05 - 1e-6));
    }
}

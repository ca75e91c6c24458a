//! Deferred shading of a rasterised frame: albedo from the procedural textures, Lambert
//! lighting from the scene's point lights plus ambient and sky terms, an exposure gain, and a
//! light optical blur so edges are not aliased staircases.

use crate::mesh::Triangle;
use crate::raster::{rasterize, NO_TRIANGLE};
use crate::scene::Materials;
use gy_geom::{PinholeCamera, Se3, Vec3};

/// Near clipping distance (m).
pub const NEAR: f32 = 0.05;

/// A noise-free rendering.
pub struct Rendered {
    pub width: usize,
    pub height: usize,
    /// RGB, row-major, 3 bytes per pixel.
    pub rgb: Vec<u8>,
    /// Exact camera depth (m), 0 where no surface.
    pub depth: Vec<f32>,
    /// Instance id per pixel (0 = static scene).
    pub instance: Vec<u16>,
    /// |cos| of the angle between the viewing ray and the surface normal.
    pub cos_view: Vec<f32>,
}

pub fn render(
    triangles: &[Triangle],
    materials: &Materials,
    lights: &[(Vec3, f32)],
    pose_wc: &Se3,
    cam: &PinholeCamera,
    exposure: f32,
) -> Rendered {
    let g = rasterize(triangles, pose_wc, cam, NEAR);
    let (w, h) = (g.width, g.height);
    let mut out = Rendered {
        width: w,
        height: h,
        rgb: vec![0; w * h * 3],
        depth: vec![0.0; w * h],
        instance: vec![0; w * h],
        cos_view: vec![0.0; w * h],
    };
    let r = pose_wc.rotation.to_rotation_matrix();
    let r = r.matrix();
    let t = pose_wc.translation.vector;
    let (fx, fy, cx, cy) = (cam.fx, cam.fy, cam.cx, cam.cy);
    let mut linear = vec![[0.0f32; 3]; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let ti = g.triangle[i];
            if ti == NO_TRIANGLE {
                continue;
            }
            let tri = &triangles[ti as usize];
            let z = g.depth[i] as f64;
            let pc = Vec3::new((x as f64 - cx) / fx * z, (y as f64 - cy) / fy * z, z);
            let ray = r * pc;
            let pw = ray + t;
            let d = pw - tri.origin;
            let tex = &materials.textures[tri.material as usize];
            let albedo = tex.sample(d.dot(&tri.u_axis) as f32, d.dot(&tri.v_axis) as f32);
            let n = tri.normal;
            let cos_view = (n.dot(&ray) / ray.norm()).abs() as f32;
            let mut light = 0.42 + 0.18 * (n.z.max(0.0) as f32) + 0.1 * cos_view;
            for &(lp, strength) in lights {
                let l = lp - pw;
                let dist2 = l.norm_squared();
                let lambert = (n.dot(&l) / dist2.sqrt()).max(0.0);
                light += strength * (lambert / (1.0 + 0.12 * dist2)) as f32;
            }
            let k = light * exposure;
            linear[i] = albedo.map(|a| a * k);
            out.depth[i] = g.depth[i];
            out.instance[i] = tri.instance;
            out.cos_view[i] = cos_view;
        }
    }
    // Optics: a [1 2 1] / 4 blur in both directions.
    let blur = |v: &[[f32; 3]], i: usize, step: usize, lo: bool, hi: bool| -> [f32; 3] {
        let a = if lo { v[i - step] } else { v[i] };
        let c = if hi { v[i + step] } else { v[i] };
        std::array::from_fn(|k| 0.25 * a[k] + 0.5 * v[i][k] + 0.25 * c[k])
    };
    let mut tmp = vec![[0.0f32; 3]; w * h];
    for y in 0..h {
        for x in 0..w {
            tmp[y * w + x] = blur(&linear, y * w + x, 1, x > 0, x + 1 < w);
        }
    }
    for y in 0..h {
        for x in 0..w {
            let c = blur(&tmp, y * w + x, w, y > 0, y + 1 < h);
            for (o, v) in out.rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].iter_mut().zip(c) {
                *o = (v + 0.5).clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}

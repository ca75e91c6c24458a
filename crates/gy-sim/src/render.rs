//! Deferred shading of a rasterised frame: albedo from the procedural textures, Lambert
//! lighting from the scene's point lights plus ambient and sky terms, an exposure gain, and a
//! light optical blur so edges are not aliased staircases.

use crate::mesh::Triangle;
use crate::raster::{rasterize, NO_TRIANGLE};
use crate::scene::Materials;
use crate::texture::TextureFilter;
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
    filter: TextureFilter,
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
            let n = tri.normal;
            let range = ray.norm();
            let cos_view = (n.dot(&ray) / range).abs() as f32;
            let (u, v) = (d.dot(&tri.u_axis) as f32, d.dot(&tri.v_axis) as f32);
            let albedo = match filter {
                TextureFilter::Bilinear => tex.sample(u, v),
                TextureFilter::Mipmap => {
                    // The pixel's footprint: range / f across the ray, stretched by 1 / cos
                    // along the surface's slope; the side of a square of that area (GPUs'
                    // isotropic level choice takes the long side and blurs grazing floors).
                    let across = (range / fx) as f32;
                    tex.sample_footprint(u, v, across / cos_view.max(0.02).sqrt())
                }
            };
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sequence::{AgentsKind, CameraKind, SceneKind, SimConfig, World};

    /// What a pixel really records: the average of the surface under it. The reference is a
    /// rendering at eight times the resolution, averaged over 8 x 8 blocks (then the same
    /// [1 2 1] blur the 1x rendering applies at its scale, so only the sampling differs).
    #[test]
    fn mip_mapping_records_what_a_pixel_integrates_and_bilinear_aliases() {
        let world = World::new(SimConfig {
            scene: SceneKind::PlantFactory,
            camera: CameraKind::Static,
            agents: AgentsKind::None,
            seed: 5,
            frames: 1,
            width: 320,
            height: 240,
            ..SimConfig::default()
        })
        .unwrap();
        let tris = &world.scene.mesh.triangles;
        let pose = world.motion.pose(0.0);
        let render_with = |cam: &PinholeCamera, filter| {
            render(
                tris,
                &world.scene.materials,
                &world.scene.lights,
                &pose,
                cam,
                1.0,
                filter,
            )
        };
        let cam = world.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let mut fine_cam = cam;
        const S: usize = 8;
        let s = S as f64;
        (fine_cam.fx, fine_cam.fy) = (s * cam.fx, s * cam.fy);
        (fine_cam.cx, fine_cam.cy) = (s * cam.cx + 0.5 * (s - 1.0), s * cam.cy + 0.5 * (s - 1.0));
        (fine_cam.width, fine_cam.height) = (S as u32 * cam.width, S as u32 * cam.height);
        let fine = render_with(&fine_cam, TextureFilter::Bilinear);
        let mut boxed = vec![0.0f32; w * h];
        for (i, v) in boxed.iter_mut().enumerate() {
            let (x, y) = (i % w, i / w);
            let sum: u32 = (0..S * S)
                .map(|k| fine.rgb[((S * y + k / S) * S * w + S * x + k % S) * 3 + 1] as u32)
                .sum();
            *v = sum as f32 / (S * S) as f32;
        }
        let blur = |v: &[f32], i: usize, step: usize| 0.25 * v[i - step] + 0.5 * v[i] + 0.25 * v[i + step];
        let mut tmp = boxed.clone();
        for y in 0..h {
            for x in 1..w - 1 {
                tmp[y * w + x] = blur(&boxed, y * w + x, 1);
            }
        }
        let mut reference = tmp.clone();
        for y in 1..h - 1 {
            for x in 0..w {
                reference[y * w + x] = blur(&tmp, y * w + x, w);
            }
        }
        // Where the two filters disagree (by more than 4 grey levels), which one records what
        // the pixel integrates? Far from the camera a pixel spans several texels.
        let (bilinear, mipmap) = (
            render_with(&cam, TextureFilter::Bilinear),
            render_with(&cam, TextureFilter::Mipmap),
        );
        let (mut bilinear_error, mut mipmap_error, mut n) = (0.0f64, 0.0f64, 0usize);
        for y in 2..h - 2 {
            for x in 2..w - 2 {
                let i = y * w + x;
                let (b, m) = (bilinear.rgb[i * 3 + 1] as f64, mipmap.rgb[i * 3 + 1] as f64);
                if (b - m).abs() > 4.0 {
                    bilinear_error += (b - reference[i] as f64).abs();
                    mipmap_error += (m - reference[i] as f64).abs();
                    n += 1;
                }
            }
        }
        assert!(n > 200, "{n} pixels where the filters disagree");
        let (bilinear_error, mipmap_error) = (bilinear_error / n as f64, mipmap_error / n as f64);
        assert!(
            mipmap_error < 0.6 * bilinear_error,
            "{n} pixels, mean error against the integrated image (grey levels): mip-mapped \
             {mipmap_error:.2}, bilinear {bilinear_error:.2}"
        );
    }
}

//! A YOLO detection dataset of the benchmark's classes (0 person, 1 robot, 2 package) from the
//! simulator: random viewpoints (often aimed at an agent), times, exposures and both scenes, so
//! people, robots and packages appear at many scales, poses, truncations and occlusions against
//! varied clutter. Layout as ultralytics/yolov5 expect: images/{train,val}, labels/{train,val},
//! data.yaml.

use crate::agents::Robot;
use crate::camera_motion::{look_at, PathLoop};
use crate::sequence::{write_file, write_png, World};
use crate::texture::TextureKind;
use crate::{AgentsKind, CameraKind, SceneKind, SimConfig, SimError, CLASS_NAMES, CLASS_PACKAGE, CLASS_ROBOT};
use gy_geom::Vec3;
use image::ExtendedColorType;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Share of images in the validation split.
pub const VAL_FRACTION: f64 = 0.1;
/// Different worlds (scene x agent layout, each with its own people, robots and clutter) the
/// images are drawn from by default. More worlds give more distinct people; the shipped model
/// was trained on a default (8-world) dataset.
pub const DEFAULT_WORLDS: usize = 8;

fn world(k: usize, seed: u64, width: u32, height: u32) -> Result<World, SimError> {
    let scene = if k.is_multiple_of(2) {
        SceneKind::Room
    } else {
        SceneKind::PlantFactory
    };
    let agents = if k % 4 < 2 {
        AgentsKind::Walking
    } else {
        AgentsKind::Sitting
    };
    let cfg = SimConfig {
        scene,
        camera: CameraKind::Static,
        agents,
        seed: seed.wrapping_mul(31).wrapping_add(k as u64),
        frames: 1,
        fps: 30.0,
        width,
        height,
        motion_blur: false,
        depth_model: crate::DepthModel::Gaussian,
        texture_filter: crate::TextureFilter::Bilinear,
        edge_dropout: crate::sensor::DEFAULT_EDGE_DROPOUT,
    };
    let mut w = World::new(cfg)?;
    // Robots with and without cargo in every world, so all classes appear everywhere.
    let (x0, x1, y0, y1) = w.scene.walk_area;
    let body = w.scene.materials.get(TextureKind::RobotBody, k as u64, cfg.seed);
    let dark = w.scene.materials.get(TextureKind::Cloth([25, 25, 28]), 1, cfg.seed);
    let card = w.scene.materials.get(TextureKind::Cardboard, 0, cfg.seed);
    for r in 0..2 {
        let instance = w.scene.new_instance(CLASS_ROBOT, true);
        let cargo = (r == 0).then(|| (w.scene.new_instance(CLASS_PACKAGE, true), card));
        let inset = 0.3 + 0.2 * r as f64;
        let path = PathLoop::new(vec![
            Vec3::new(x0 + inset, y0 + inset, 0.0),
            Vec3::new(x1 - inset, y0 + inset, 0.0),
            Vec3::new(x1 - inset, y1 - inset, 0.0),
            Vec3::new(x0 + inset, y1 - inset, 0.0),
        ]);
        w.robots.push(Robot {
            instance,
            body,
            dark,
            path,
            speed: 0.5,
            phase: 7.0 * r as f64,
            cargo,
        });
    }
    Ok(w)
}

/// What [`write_detection_dataset`] makes.
#[derive(Debug, Clone, Copy)]
pub struct DatasetSpec {
    pub seed: u64,
    /// Images in all (a tenth, [`VAL_FRACTION`], go to the validation split).
    pub images: usize,
    /// Worlds the images are drawn from in turn.
    pub worlds: usize,
    pub width: u32,
    pub height: u32,
    /// Also write `visibility/{train,val}/<stem>.txt`: for each line of the label file, in the
    /// same order, `share visible silhouette in_frame projected`
    /// ([`crate::labels::Visibility`]): how occluded and how truncated each object is, for
    /// benchmarks that bin results by them. Off by default: it renders every labelled object
    /// once more, alone.
    pub visibility: bool,
}

/// Write the images (and labels) of `spec` to `out`; `progress` gets the number done.
pub fn write_detection_dataset(
    spec: &DatasetSpec,
    out: &Path,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<usize, SimError> {
    let DatasetSpec {
        seed,
        images,
        worlds,
        width,
        height,
        visibility,
    } = *spec;
    if images == 0 {
        return Err(SimError::Invalid("--images must be at least 1".into()));
    }
    if worlds == 0 {
        return Err(SimError::Invalid("--worlds must be at least 1".into()));
    }
    // Built in parallel: each takes ~0.65 s on one core (its scene, textures and agents), which
    // with 64 worlds was most of a small dataset's time. Each is seeded by its index alone.
    let built = (0..worlds)
        .into_par_iter()
        .map(|k| world(k, seed, width, height))
        .collect::<Result<Vec<_>, _>>()?;
    let kinds: &[&str] = if visibility {
        &["images", "labels", "visibility"]
    } else {
        &["images", "labels"]
    };
    for split in ["train", "val"] {
        for kind in kinds {
            let d = out.join(kind).join(split);
            std::fs::create_dir_all(&d).map_err(|source| SimError::Write {
                path: d.clone(),
                source,
            })?;
        }
    }
    let n_val = ((images as f64 * VAL_FRACTION).round() as usize)
        .clamp(usize::from(images > 1), images.saturating_sub(1).max(1));
    let done = AtomicUsize::new(0);
    let labels_total = AtomicUsize::new(0);
    (0..images).into_par_iter().try_for_each(|i| -> Result<(), SimError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (i as u64).wrapping_mul(0xD1B5_4A32_D192_ED03));
        let w = &built[i % worlds];
        let t = rng.gen_range(0.0..120.0);
        let (x0, x1, y0, y1) = w.scene.walk_area;
        let agents: Vec<Vec3> = {
            let m = w.dynamic_mesh(t);
            let mut centres: Vec<(u16, Vec3, usize)> = Vec::new();
            for tri in &m.triangles {
                match centres.iter_mut().find(|c| c.0 == tri.instance) {
                    Some(c) => {
                        c.1 += tri.v[0];
                        c.2 += 1;
                    }
                    None => centres.push((tri.instance, tri.v[0], 1)),
                }
            }
            centres.into_iter().map(|(_, s, n)| s / n as f64).collect()
        };
        // Aim at an agent most of the time, from 1 to 6 m, at robot to standing eye height.
        let height = rng.gen_range(0.3..1.9);
        let (position, target) = if !agents.is_empty() && rng.gen::<f64>() < 0.8 {
            let a = agents[rng.gen_range(0..agents.len())];
            let dist = rng.gen_range(1.0..6.0);
            let ang = rng.gen_range(0.0..std::f64::consts::TAU);
            let p = Vec3::new(
                (a.x + dist * ang.cos()).clamp(x0 - 0.5, x1 + 0.5),
                (a.y + dist * ang.sin()).clamp(y0 - 0.5, y1 + 0.5),
                height,
            );
            let jitter = Vec3::new(
                rng.gen_range(-0.6..0.6),
                rng.gen_range(-0.6..0.6),
                rng.gen_range(-0.4..0.4),
            );
            (p, a + jitter)
        } else {
            let p = Vec3::new(rng.gen_range(x0..x1), rng.gen_range(y0..y1), height);
            let yaw = rng.gen_range(0.0..std::f64::consts::TAU);
            (p, p + Vec3::new(yaw.cos(), yaw.sin(), rng.gen_range(-0.4..0.3)))
        };
        let pose = look_at(position, target);
        let exposure = rng.gen_range(0.6..1.4);
        let f = w.render_at(t, &pose, exposure, rng.gen());
        let split = if i < n_val { "val" } else { "train" };
        let name = format!("{i:06}");
        write_png(
            &out.join(format!("images/{split}/{name}.png")),
            f.width,
            f.height,
            &f.rgb,
            ExtendedColorType::Rgb8,
        )?;
        let mut text = String::new();
        let instances = w.labelled_instances(&f.instance, f.width, f.height);
        for b in &instances {
            let (c, x, y, bw, bh) = b.yolo(f.width, f.height);
            let _ = writeln!(text, "{c} {x:.6} {y:.6} {bw:.6} {bh:.6}");
        }
        labels_total.fetch_add(instances.len(), Ordering::Relaxed);
        write_file(&out.join(format!("labels/{split}/{name}.txt")), text)?;
        if visibility {
            let mut text = String::new();
            for v in w.visibility(t, &pose, &instances) {
                let _ = writeln!(
                    text,
                    "{:.4} {} {} {:.4} {}",
                    v.share(),
                    v.visible,
                    v.silhouette,
                    v.in_frame(),
                    v.projected
                );
            }
            write_file(&out.join(format!("visibility/{split}/{name}.txt")), text)?;
        }
        progress(done.fetch_add(1, Ordering::Relaxed) + 1);
        Ok(())
    })?;
    let names = CLASS_NAMES.map(|n| n.to_string()).join(", ");
    // The dataset root as an absolute path: yolov5 resolves a relative `path` against its own
    // folder and gyslam against the yaml's, so the `--out` as typed (relative to the working
    // directory) would be right for neither.
    let root = std::fs::canonicalize(out).unwrap_or_else(|_| out.to_path_buf());
    write_file(
        &out.join("data.yaml"),
        format!("# gyslam sim detection-dataset --seed {seed} --images {images} --worlds {worlds} --size {width}x{height}\npath: {}\ntrain: images/train\nval: images/val\nnc: 3\nnames: [{names}]\n", root.display()),
    )?;
    Ok(labels_total.into_inner())
}

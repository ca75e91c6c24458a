//! Sequence generation: the world (scene, agents, camera motion) for a configuration, and
//! writing it out in TUM RGB-D layout with labels, masks, instances and the static cloud.

use crate::agents::{Behaviour, Person, PersonLook, Robot};
use crate::camera_motion::{look_at, Motion, PathLoop};
use crate::mesh::Mesh;
use crate::render::render;
use crate::scene::Scene;
use crate::sensor::{colour_noise, depth_to_raw, DepthModel, DEFAULT_EDGE_DROPOUT, DEPTH_FACTOR};
use crate::texture::TextureFilter;
use crate::texture::{ClothPattern, TextureKind};
use crate::{SimError, CLASS_PACKAGE, CLASS_PERSON, CLASS_ROBOT};
use gy_geom::{Distortion, PinholeCamera, Vec3};
use gy_io::{Settings, SettingsFormat, Trajectory};
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SceneKind {
    Room,
    PlantFactory,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraKind {
    Xyz,
    Rpy,
    HalfSphere,
    Static,
    WheeledSlow,
    WheeledFast,
    Handheld,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AgentsKind {
    None,
    Sitting,
    Walking,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    pub scene: SceneKind,
    pub camera: CameraKind,
    pub agents: AgentsKind,
    pub seed: u64,
    pub frames: usize,
    pub fps: f64,
    pub width: u32,
    pub height: u32,
    /// Average three renderings over half the frame interval (the shutter time).
    pub motion_blur: bool,
    /// How exact depth becomes the sensor's reading.
    pub depth_model: DepthModel,
    /// How pixels sample the surfaces' textures.
    pub texture_filter: TextureFilter,
    /// The share of pixels beside a depth discontinuity that read no depth
    /// ([`DEFAULT_EDGE_DROPOUT`] in the suite).
    pub edge_dropout: f32,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            scene: SceneKind::Room,
            camera: CameraKind::Xyz,
            agents: AgentsKind::Walking,
            seed: 0,
            frames: 900,
            fps: 30.0,
            width: 640,
            height: 480,
            motion_blur: false,
            depth_model: DepthModel::Gaussian,
            texture_filter: TextureFilter::Bilinear,
            edge_dropout: DEFAULT_EDGE_DROPOUT,
        }
    }
}

/// Share of people whose shirt has a pattern (stripes, plaid, checks or a print).
pub const SHIRT_PATTERNED_SHARE: f64 = 0.75;

/// Timestamp of the first frame (TUM sequences use Unix times).
pub const T0: f64 = 1_700_000_000.0;
/// Ground-truth rate, like the TUM motion-capture system.
pub const GROUNDTRUTH_HZ: f64 = 100.0;

/// Everything needed to render any frame of a sequence.
pub struct World {
    pub config: SimConfig,
    pub scene: Scene,
    pub people: Vec<Person>,
    pub robots: Vec<Robot>,
    pub motion: Motion,
    pub camera: PinholeCamera,
}

/// TUM fr3's calibration (as ORB-SLAM's TUM3.yaml), scaled to the image size.
pub fn camera_for(width: u32, height: u32) -> PinholeCamera {
    let (sx, sy) = (width as f64 / 640.0, height as f64 / 480.0);
    PinholeCamera {
        fx: 535.4 * sx,
        fy: 539.2 * sy,
        cx: 320.1 * sx,
        cy: 247.6 * sy,
        width,
        height,
        distortion: Distortion::default(),
    }
}

fn rect_loop(x0: f64, y0: f64, x1: f64, y1: f64) -> PathLoop {
    PathLoop::new(vec![
        Vec3::new(x0, y0, 0.0),
        Vec3::new(x1, y0, 0.0),
        Vec3::new(x1, y1, 0.0),
        Vec3::new(x0, y1, 0.0),
    ])
}

impl World {
    pub fn new(config: SimConfig) -> Result<World, SimError> {
        if config.frames == 0 || !config.fps.is_finite() || config.fps <= 0.0 || config.width < 64 || config.height < 48
        {
            return Err(SimError::Invalid(format!(
                "need frames > 0, fps > 0 and at least 64x48 pixels (got {} frames, {} fps, {}x{})",
                config.frames, config.fps, config.width, config.height
            )));
        }
        let seed = config.seed;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xA6E7_5EED);
        let mut scene = match config.scene {
            SceneKind::Room => Scene::room(seed),
            SceneKind::PlantFactory => Scene::plant_factory(seed),
        };
        let phase = rng.gen_range(0.0..30.0);
        let base = look_at(scene.camera_base, scene.camera_target);
        let room = config.scene == SceneKind::Room;
        let motion = match config.camera {
            CameraKind::Xyz => Motion::Xyz {
                base,
                amplitude: 0.25,
                phase,
            },
            CameraKind::Rpy => Motion::Rpy {
                base,
                amplitude: 15f64.to_radians(),
                phase,
            },
            CameraKind::HalfSphere => Motion::HalfSphere {
                centre: scene.camera_base,
                radius: 0.5,
                target: scene.camera_target,
                phase,
            },
            CameraKind::Static => Motion::Static { base, phase },
            CameraKind::Handheld => {
                let path = if room {
                    rect_loop(-1.3, -2.0, 1.3, -1.2)
                } else {
                    rect_loop(-5.5, -0.3, 5.5, 0.3)
                };
                Motion::Handheld {
                    path,
                    height: 1.45,
                    target_height: 1.0,
                    phase,
                }
            }
            CameraKind::WheeledSlow | CameraKind::WheeledFast => {
                let path = if room {
                    rect_loop(-2.2, -2.0, 2.2, -1.1)
                } else {
                    rect_loop(-5.8, -0.35, 5.8, 0.35)
                };
                let speed = if config.camera == CameraKind::WheeledSlow {
                    0.4
                } else {
                    0.8
                };
                Motion::Wheeled {
                    path,
                    height: 0.35,
                    elevation: 10f64.to_radians(),
                    speed,
                    phase,
                }
            }
        };
        let mut people = Vec::new();
        let mut robots = Vec::new();
        let cloth_colour = |rng: &mut ChaCha8Rng| -> [u8; 3] { std::array::from_fn(|_| rng.gen_range(30..220u8)) };
        let cloth = |scene: &mut Scene, rng: &mut ChaCha8Rng| {
            let c = cloth_colour(rng);
            scene.materials.get(TextureKind::Cloth(c), 0, seed)
        };
        // Most shirts carry a pattern, as people's clothes do: with plain shirts only, a person
        // had so few corners that plain SLAM hardly saw them (0.16% of its inliers on walking
        // xyz) where ORB-SLAM3 on TUM's walking sequences loses 0.2-0.8 m to them. The pattern
        // is drawn from its own stream, keyed by the world's seed and the shirt's colour, so
        // every other draw of the world (paths, seats, colours, clutter) stays as it was.
        let shirt = |scene: &mut Scene, rng: &mut ChaCha8Rng| {
            let c = cloth_colour(rng);
            let key = u64::from_le_bytes([c[0], c[1], c[2], 0x5A, 0x17, 0xC3, 0x2E, 0x91]);
            let mut look = ChaCha8Rng::seed_from_u64(seed.rotate_left(17) ^ key);
            if !look.gen_bool(SHIRT_PATTERNED_SHARE) {
                return scene.materials.get(TextureKind::Cloth(c), 0, seed);
            }
            let mut accent: [u8; 3] = std::array::from_fn(|_| look.gen_range(20..236u8));
            let luma = |k: [u8; 3]| 0.299 * f64::from(k[0]) + 0.587 * f64::from(k[1]) + 0.114 * f64::from(k[2]);
            if (luma(accent) - luma(c)).abs() < 60.0 {
                // Too little contrast to read as a pattern: push the accent to the other end.
                let target = if luma(c) > 128.0 { 0.25 } else { 4.0 };
                accent = accent.map(|a| (f64::from(a) * target).clamp(15.0, 245.0) as u8);
            }
            let period = look.gen_range(8..=25u8);
            let pattern = match look.gen_range(0..4) {
                0 => ClothPattern::Stripes { period },
                1 => ClothPattern::Plaid { period },
                2 => ClothPattern::Checks { period },
                _ => ClothPattern::Print,
            };
            let kind = TextureKind::PatternedCloth {
                base: c,
                accent,
                pattern,
            };
            scene.materials.get(kind, 0, seed)
        };
        let person = |scene: &mut Scene, rng: &mut ChaCha8Rng, behaviour: Behaviour| {
            let look = PersonLook {
                shirt: shirt(scene, rng),
                trousers: cloth(scene, rng),
                skin: scene.materials.get(TextureKind::Skin, 0, seed),
            };
            let instance = scene.new_instance(CLASS_PERSON, true);
            Person {
                instance,
                look,
                behaviour,
                carry: None,
            }
        };
        let duration = config.frames as f64 / config.fps;
        match (config.agents, room) {
            (AgentsKind::None, _) => {}
            (AgentsKind::Walking, true) => {
                // Two people circling the desk in opposite directions: in view most of the time.
                let a = rect_loop(-1.5, -0.45, 1.5, 1.55);
                let mut pts = a.points.clone();
                pts.reverse();
                let b = PathLoop::new(pts);
                let pa = rng.gen_range(0.0..5.0);
                people.push(person(
                    &mut scene,
                    &mut rng,
                    Behaviour::Walk {
                        path: a,
                        speed: 0.9,
                        phase: pa,
                    },
                ));
                people.push(person(
                    &mut scene,
                    &mut rng,
                    Behaviour::Walk {
                        path: b,
                        speed: 0.8,
                        phase: pa + 4.0,
                    },
                ));
            }
            (AgentsKind::Sitting, _) => {
                // Room: the desk chairs. Plant factory: workers tending the racks on low stools.
                let seats: Vec<(Vec3, f64)> = if room {
                    scene.seats.clone()
                } else {
                    [(-2.0, 1.0), (2.5, -1.0)]
                        .iter()
                        .map(|&(x, side): &(f64, f64)| {
                            (Vec3::new(x, side * 0.75, 0.45), side * std::f64::consts::FRAC_PI_2)
                        })
                        .collect()
                };
                for (k, &(seat, yaw)) in seats.iter().enumerate() {
                    // One of them stands up for a few seconds, as in fr3 sitting_*.
                    let from = if k == 0 {
                        rng.gen_range(0.3..0.6) * duration
                    } else {
                        f64::INFINITY
                    };
                    let phase = rng.gen_range(0.0..10.0);
                    people.push(person(
                        &mut scene,
                        &mut rng,
                        Behaviour::Sit {
                            seat,
                            yaw,
                            stand_from: from,
                            stand_to: from + 4.0,
                            phase,
                        },
                    ));
                }
            }
            (AgentsKind::Walking, false) => {
                let a = rect_loop(-5.5, -0.5, 5.5, 0.5);
                let mut pts = a.points.clone();
                pts.reverse();
                let b = PathLoop::new(pts);
                let (ph_a, ph_b) = (rng.gen_range(0.0..8.0), rng.gen_range(0.0..8.0));
                people.push(person(
                    &mut scene,
                    &mut rng,
                    Behaviour::Walk {
                        path: a,
                        speed: 1.0,
                        phase: ph_a,
                    },
                ));
                // The second person carries a package.
                let mut carrier = person(
                    &mut scene,
                    &mut rng,
                    Behaviour::Walk {
                        path: b,
                        speed: 0.9,
                        phase: ph_b,
                    },
                );
                let card = scene.materials.get(TextureKind::Cardboard, 0, seed);
                carrier.carry = Some((scene.new_instance(CLASS_PACKAGE, true), card));
                people.push(carrier);
                let body = scene.materials.get(TextureKind::RobotBody, 0, seed);
                let dark = scene.materials.get(TextureKind::Cloth([25, 25, 28]), 1, seed);
                let card = scene.materials.get(TextureKind::Cardboard, 0, seed);
                let instance = scene.new_instance(CLASS_ROBOT, true);
                let cargo = scene.new_instance(CLASS_PACKAGE, true);
                robots.push(Robot {
                    instance,
                    body,
                    dark,
                    path: rect_loop(-5.0, -0.25, 5.0, 0.25),
                    speed: 0.6,
                    phase: rng.gen_range(0.0..10.0),
                    cargo: Some((cargo, card)),
                });
            }
        }
        Ok(World {
            camera: camera_for(config.width, config.height),
            config,
            scene,
            people,
            robots,
            motion,
        })
    }

    /// Seconds from the start of frame `i`.
    pub fn frame_time(&self, i: usize) -> f64 {
        i as f64 / self.config.fps
    }

    /// The moving agents' triangles at time `t`.
    pub fn dynamic_mesh(&self, t: f64) -> Mesh {
        let mut m = Mesh::new();
        for p in &self.people {
            p.mesh_at(t, &mut m);
        }
        for r in &self.robots {
            r.mesh_at(t, &mut m);
        }
        m
    }

    /// Render frame `i`: noisy RGB, raw depth, instance mask.
    pub fn frame(&self, i: usize) -> FrameData {
        let t = self.frame_time(i);
        let exposure = 1.0 + 0.06 * (2.0 * std::f64::consts::PI * t / 7.0 + self.config.seed as f64).sin() as f32;
        let noise_seed = self.config.seed.wrapping_mul(1_000_003) ^ (i as u64).wrapping_mul(0x9E37_79B9);
        let pose = self.motion.pose(t);
        let mut r = self.render_clean(t, &pose, exposure);
        if self.config.motion_blur {
            // A shutter open for half the frame interval, centred on the frame time (where
            // the ground truth is): colour from three instants, depth from the centre.
            let half = 0.25 / self.config.fps;
            let a = self.render_clean(t - half, &self.motion.pose(t - half), exposure);
            let b = self.render_clean(t + half, &self.motion.pose(t + half), exposure);
            for ((c, &x), &y) in r.rgb.iter_mut().zip(&a.rgb).zip(&b.rgb) {
                *c = ((x as u16 + 2 * *c as u16 + y as u16 + 2) / 4) as u8;
            }
        }
        self.with_sensor_noise(r, noise_seed)
    }

    fn render_clean(&self, t: f64, pose: &gy_geom::Se3, exposure: f32) -> crate::render::Rendered {
        let mut tris = self.scene.mesh.triangles.clone();
        tris.extend(self.dynamic_mesh(t).triangles);
        render(
            &tris,
            &self.scene.materials,
            &self.scene.lights,
            pose,
            &self.camera,
            exposure,
            self.config.texture_filter,
        )
    }

    fn with_sensor_noise(&self, r: crate::render::Rendered, noise_seed: u64) -> FrameData {
        let mut rng = ChaCha8Rng::seed_from_u64(noise_seed);
        let depth = depth_to_raw(
            &r.depth,
            &r.cos_view,
            r.width,
            r.height,
            self.config.depth_model,
            self.config.edge_dropout,
            &mut rng,
        );
        let mut rgb = r.rgb;
        colour_noise(&mut rgb, 2.0, &mut rng);
        FrameData {
            width: r.width,
            height: r.height,
            rgb,
            depth,
            instance: r.instance,
        }
    }

    /// Render the world at time `t` from camera pose `pose`, with an exposure gain and the seed
    /// of the sensor noise.
    pub fn render_at(&self, t: f64, pose: &gy_geom::Se3, exposure: f32, noise_seed: u64) -> FrameData {
        self.with_sensor_noise(self.render_clean(t, pose, exposure), noise_seed)
    }
}

/// `ORBextractor.nFeatures` of a 640x480 sequence's settings.yaml (TUM's files say 1000). The
/// pose jitter on the simulator's textures averages down with the keypoint count (about the
/// square-root law: 1.67 / 1.36 / 1.00 mm for 500 / 1000 / 2000 on a still empty room), and
/// 1500 still fits the 33-ms frame budget on two cores with detection on every frame, where
/// 2000 did not (34.5 ms). One sequential run of each of the suite's ten sequences, 1500
/// against 1000: geometric means of the ATE ratio 0.79 (box-depth), 0.91 (box), 0.87 (no
/// filter); docs/BENCHMARKS.md.
pub const SIM_FEATURES: u32 = 1500;

/// The feature budget for a `width` x `height` sequence: [`SIM_FEATURES`] per 640x480 of image
/// area (the same keypoint density), never below TUM's 1000.
pub fn sim_features(width: usize, height: usize) -> u32 {
    let share = (width * height) as f64 / (640.0 * 480.0);
    ((SIM_FEATURES as f64 * share).round() as u32).max(1000)
}

pub struct FrameData {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
    pub depth: Vec<u16>,
    pub instance: Vec<u16>,
}

/// What was written.
#[derive(Debug, Clone)]
pub struct SequenceSummary {
    pub frames: usize,
    pub groundtruth_poses: usize,
    pub static_points: usize,
}

pub(crate) fn write_file(path: &Path, data: impl AsRef<[u8]>) -> Result<(), SimError> {
    std::fs::write(path, data).map_err(|source| SimError::Write {
        path: path.to_path_buf(),
        source,
    })
}

pub(crate) fn write_png(
    path: &Path,
    width: usize,
    height: usize,
    data: &[u8],
    colour: ExtendedColorType,
) -> Result<(), SimError> {
    let file = std::fs::File::create(path).map_err(|source| SimError::Write {
        path: path.to_path_buf(),
        source,
    })?;
    let enc = PngEncoder::new_with_quality(std::io::BufWriter::new(file), CompressionType::Fast, FilterType::Sub);
    enc.write_image(data, width as u32, height as u32, colour)
        .map_err(|source| SimError::Image {
            path: path.to_path_buf(),
            source,
        })
}

/// `ImageEncoder::write_image` takes 16-bit samples in native byte order (it writes PNG's big-endian itself).
fn ne_bytes(v: &[u16]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_ne_bytes()).collect()
}

/// The timestamp of frame `i` as TUM writes it in file names.
pub fn stamp(world: &World, i: usize) -> String {
    format!("{:.6}", T0 + world.frame_time(i))
}

/// Write the whole sequence to `out`; `progress` is called with the number of frames done.
pub fn write_sequence(
    config: &SimConfig,
    out: &Path,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<SequenceSummary, SimError> {
    let world = World::new(*config)?;
    for sub in ["rgb", "depth", "labels", "masks"] {
        let d = out.join(sub);
        std::fs::create_dir_all(&d).map_err(|source| SimError::Write {
            path: d.clone(),
            source,
        })?;
    }
    let done = AtomicUsize::new(0);
    (0..config.frames)
        .into_par_iter()
        .try_for_each(|i| -> Result<(), SimError> {
            let f = world.frame(i);
            let s = stamp(&world, i);
            write_png(
                &out.join(format!("rgb/{s}.png")),
                f.width,
                f.height,
                &f.rgb,
                ExtendedColorType::Rgb8,
            )?;
            write_png(
                &out.join(format!("depth/{s}.png")),
                f.width,
                f.height,
                &ne_bytes(&f.depth),
                ExtendedColorType::L16,
            )?;
            write_png(
                &out.join(format!("masks/{s}.png")),
                f.width,
                f.height,
                &ne_bytes(&f.instance),
                ExtendedColorType::L16,
            )?;
            let mut labels = String::new();
            for (c, x, y, w, h) in world.labels(&f.instance, f.width, f.height) {
                let _ = writeln!(labels, "{c} {x:.6} {y:.6} {w:.6} {h:.6}");
            }
            write_file(&out.join(format!("labels/{s}.txt")), labels)?;
            progress(done.fetch_add(1, Ordering::Relaxed) + 1);
            Ok(())
        })?;

    // The options left at their defaults are not written, so that the suite's headers stay
    // as they were before those options existed.
    let what = format!(
        "gyslam sim --scene {:?} --camera {:?} --agents {:?} --seed {} --frames {} --fps {} --size {}x{}{}{}{}{}",
        config.scene,
        config.camera,
        config.agents,
        config.seed,
        config.frames,
        config.fps,
        config.width,
        config.height,
        if config.motion_blur { " --motion-blur" } else { "" },
        if config.depth_model == DepthModel::Kinect {
            " --depth-model kinect"
        } else {
            ""
        },
        if config.texture_filter == TextureFilter::Mipmap {
            " --texture-filter mipmap"
        } else {
            ""
        },
        if config.edge_dropout != DEFAULT_EDGE_DROPOUT {
            format!(" --depth-edge-dropout {}", config.edge_dropout)
        } else {
            String::new()
        },
    );
    let (mut rgb_txt, mut depth_txt, mut assoc) = (
        format!("# color images\n# file: '{what}'\n# timestamp filename\n"),
        format!("# depth maps\n# file: '{what}'\n# timestamp filename\n"),
        String::new(),
    );
    for i in 0..config.frames {
        let s = stamp(&world, i);
        let _ = writeln!(rgb_txt, "{s} rgb/{s}.png");
        let _ = writeln!(depth_txt, "{s} depth/{s}.png");
        let _ = writeln!(assoc, "{s} rgb/{s}.png {s} depth/{s}.png");
    }
    write_file(&out.join("rgb.txt"), rgb_txt)?;
    write_file(&out.join("depth.txt"), depth_txt)?;
    write_file(&out.join("associations.txt"), assoc)?;

    // Ground truth at 100 Hz over the frames' time span.
    let span = world.frame_time(config.frames - 1);
    let n_gt = (span * GROUNDTRUTH_HZ).floor() as usize + 1;
    let stamps: Vec<f64> = (0..n_gt)
        .map(|k| ((T0 + k as f64 / GROUNDTRUTH_HZ) * 1e4).round() / 1e4)
        .collect();
    let poses = (0..n_gt)
        .map(|k| world.motion.pose(k as f64 / GROUNDTRUTH_HZ))
        .collect();
    let gt = Trajectory::new(stamps, poses);
    let mut gt_text = format!("# ground truth trajectory\n# file: '{what}'\n# timestamp tx ty tz qx qy qz qw\n");
    gt_text.push_str(&gt.to_tum_string());
    write_file(&out.join("groundtruth.txt"), gt_text)?;

    let mut settings = Settings::preset("TUM3").expect("TUM3 preset exists");
    settings.format = SettingsFormat::OrbSlam3;
    settings.camera = world.camera;
    settings.fps = config.fps;
    settings.depth_map_factor = DEPTH_FACTOR;
    settings.orb.n_features = sim_features(config.width as usize, config.height as usize);
    write_file(&out.join("settings.yaml"), settings.to_orbslam3_yaml())?;

    let mut inst = String::from("# instance_id class dynamic (class: 0 person, 1 robot, 2 package)\n");
    for i in &world.scene.instances {
        let _ = writeln!(inst, "{} {} {}", i.id, i.class, u8::from(i.dynamic));
    }
    write_file(&out.join("instances.txt"), inst)?;

    let points = static_points(&world.scene, 0.019);
    let mut cloud = gy_dense::PointCloud::colored();
    for (p, c) in points {
        cloud.push(p, c);
    }
    write_file(&out.join("scene_static.pcd"), gy_dense::pcd::pcd_bytes(&cloud))?;
    Ok(SequenceSummary {
        frames: config.frames,
        groundtruth_poses: n_gt,
        static_points: cloud.len(),
    })
}

/// Points on every static surface on a grid of `spacing` in each face's texture frame (so at
/// most `spacing` apart, whatever the triangle's shape), with their albedo colour.
pub fn static_points(scene: &Scene, spacing: f64) -> Vec<([f32; 3], [u8; 3])> {
    let dynamic: Vec<u16> = scene.instances.iter().filter(|i| i.dynamic).map(|i| i.id).collect();
    let mut pts = Vec::new();
    for t in &scene.mesh.triangles {
        if dynamic.contains(&t.instance) {
            continue;
        }
        // The triangle in its face's (u, v) coordinates.
        let uv: Vec<(f64, f64)> =
            t.v.iter()
                .map(|p| ((p - t.origin).dot(&t.u_axis), (p - t.origin).dot(&t.v_axis)))
                .collect();
        let (u0, u1) = (
            uv.iter().map(|p| p.0).fold(f64::MAX, f64::min),
            uv.iter().map(|p| p.0).fold(f64::MIN, f64::max),
        );
        let (v0, v1) = (
            uv.iter().map(|p| p.1).fold(f64::MAX, f64::min),
            uv.iter().map(|p| p.1).fold(f64::MIN, f64::max),
        );
        let edge = |a: (f64, f64), b: (f64, f64), p: (f64, f64)| (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0);
        let area = edge(uv[0], uv[1], uv[2]);
        if area.abs() < 1e-12 {
            continue;
        }
        let tex = &scene.materials.textures[t.material as usize];
        // Grid points on multiples of `spacing` (shared by the two triangles of a quad; the
        // half-open test keeps the diagonal's points once).
        let (i0, i1) = ((u0 / spacing).ceil() as i64, (u1 / spacing).floor() as i64);
        let (j0, j1) = ((v0 / spacing).ceil() as i64, (v1 / spacing).floor() as i64);
        for i in i0..=i1 {
            for j in j0..=j1 {
                let p = (i as f64 * spacing, j as f64 * spacing);
                let (e0, e1, e2) = (
                    edge(uv[1], uv[2], p) / area,
                    edge(uv[2], uv[0], p) / area,
                    edge(uv[0], uv[1], p) / area,
                );
                if e0 < 0.0 || e1 < 0.0 || e2 <= 0.0 {
                    continue;
                }
                let w = t.origin + t.u_axis * p.0 + t.v_axis * p.1;
                let c = tex.sample(p.0 as f32, p.1 as f32);
                pts.push((
                    [w.x as f32, w.y as f32, w.z as f32],
                    c.map(|x| x.clamp(0.0, 255.0) as u8),
                ));
            }
        }
    }
    pts
}

/// The path under `out` of frame `i`'s file in `sub` with extension `ext`.
pub fn frame_path(out: &Path, world: &World, i: usize, sub: &str, ext: &str) -> PathBuf {
    out.join(sub).join(format!("{}.{ext}", stamp(world, i)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{AgentsKind, CameraKind, SceneKind};

    #[test]
    fn most_shirts_are_patterned_and_trousers_stay_plain() {
        let (mut shirts, mut patterned) = (0, 0);
        for seed in 0..12 {
            let world = World::new(SimConfig {
                scene: if seed % 2 == 0 {
                    SceneKind::Room
                } else {
                    SceneKind::PlantFactory
                },
                camera: CameraKind::Static,
                agents: if seed % 4 < 2 {
                    AgentsKind::Walking
                } else {
                    AgentsKind::Sitting
                },
                seed,
                frames: 1,
                fps: 30.0,
                width: 64,
                height: 48,
                motion_blur: false,
                depth_model: DepthModel::Gaussian,
                texture_filter: crate::TextureFilter::Bilinear,
                edge_dropout: crate::sensor::DEFAULT_EDGE_DROPOUT,
            })
            .unwrap();
            for p in &world.people {
                let kind = |id| world.scene.materials.kind(id);
                assert!(matches!(kind(p.look.trousers), TextureKind::Cloth(_)));
                shirts += 1;
                patterned += usize::from(matches!(kind(p.look.shirt), TextureKind::PatternedCloth { .. }));
            }
        }
        // 0.75 of ~24 shirts: a share far from 0 and 1 shows both kinds are drawn.
        assert!(shirts >= 20, "{shirts} shirts");
        assert!(
            patterned * 10 >= shirts * 5 && patterned < shirts,
            "{patterned} of {shirts}"
        );
    }
}

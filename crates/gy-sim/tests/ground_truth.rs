//! The simulator's ground truth, checked through the files it writes (as SLAM code sees them):
//! depth, intrinsics and poses agree; labels box exactly the visible agent pixels; generation
//! is bit-identical for the same arguments.

use gy_geom::Vec3;
use gy_io::{SequenceOptions, Settings, TumSequence};
use gy_sim::{write_sequence, AgentsKind, CameraKind, SceneKind, SimConfig};
use std::collections::BTreeMap;
use std::path::Path;

fn config(scene: SceneKind, camera: CameraKind, agents: AgentsKind, seed: u64) -> SimConfig {
    SimConfig {
        scene,
        camera,
        agents,
        seed,
        frames: 31,
        fps: 30.0,
        width: 320,
        height: 240,
        motion_blur: false,
        depth_model: gy_sim::DepthModel::Gaussian,
        texture_filter: gy_sim::TextureFilter::Bilinear,
        edge_dropout: gy_sim::sensor::DEFAULT_EDGE_DROPOUT,
    }
}

fn generate(cfg: &SimConfig, dir: &Path) {
    write_sequence(cfg, dir, &|_| {}).unwrap();
}

fn read_mask(path: &Path) -> (usize, usize, Vec<u16>) {
    match image::open(path).unwrap() {
        image::DynamicImage::ImageLuma16(m) => (m.width() as usize, m.height() as usize, m.into_raw()),
        other => panic!("mask must be 16-bit, got {:?}", other.color()),
    }
}

/// Median relative depth difference of static pixels of frame `a` re-projected into frame `b`.
fn reprojection_error(dir: &Path, a: usize, b: usize) -> (f64, usize) {
    eprint!("{a}->{b}: ");
    let seq = TumSequence::open(dir, SequenceOptions::default()).unwrap();
    let settings = Settings::load(dir.join("settings.yaml")).unwrap();
    let cam = settings.camera;
    let gt = seq.groundtruth.as_ref().unwrap();
    let pose_at = |t: f64| {
        let k = gt
            .stamps
            .iter()
            .position(|&s| (s - t).abs() < 1e-4)
            .expect("a ground-truth pose at the frame time");
        gt.poses[k]
    };
    let (fa, fb) = (seq.load_frame(a).unwrap(), seq.load_frame(b).unwrap());
    let (pa, pb) = (pose_at(fa.timestamp), pose_at(fb.timestamp));
    let stem = |i: usize| seq.frames[i].rgb.file_stem().unwrap().to_string_lossy().into_owned();
    let (_, _, mask_a) = read_mask(&dir.join(format!("masks/{}.png", stem(a))));
    let (_, _, mask_b) = read_mask(&dir.join(format!("masks/{}.png", stem(b))));
    let (w, h) = (cam.width as usize, cam.height as usize);
    let to_b = pb.inverse() * pa;
    let mut rel = Vec::new();
    for y in (2..h - 2).step_by(2) {
        for x in (2..w - 2).step_by(2) {
            let i = y * w + x;
            let Some(z) = fa.depth.metres(x as u32, y as u32) else {
                continue;
            };
            // Away from occlusion boundaries: a smooth 5x5 neighbourhood of static pixels.
            let smooth = (-2i32..=2).all(|dy| {
                (-2i32..=2).all(|dx| {
                    let (xx, yy) = ((x as i32 + dx) as u32, (y as i32 + dy) as u32);
                    mask_a[yy as usize * w + xx as usize] == 0
                        && fa.depth.metres(xx, yy).is_some_and(|zz| (zz - z).abs() < 0.03 * z)
                })
            });
            if mask_a[i] != 0 || !smooth {
                continue;
            }
            let p = cam.unproject_undistorted(x as f64, y as f64, z);
            let q = to_b * nalgebra::Point3::from(p);
            let Some(uv) = cam.project(&Vec3::new(q.x, q.y, q.z)) else {
                continue;
            };
            let (u, v) = (uv.x.round(), uv.y.round());
            if u < 0.0 || v < 0.0 || u >= w as f64 || v >= h as f64 {
                continue;
            }
            let j = v as usize * w + u as usize;
            let Some(zb) = fb.depth.metres(u as u32, v as u32) else {
                continue;
            };
            // Occluded in b (something nearer), or a moving object there: not comparable.
            if mask_b[j] != 0 || zb < q.z * 0.97 {
                continue;
            }
            rel.push((zb - q.z).abs() / q.z);
        }
    }
    rel.sort_by(f64::total_cmp);
    eprintln!("median {:.4}% over {} pixels", 100.0 * rel[rel.len() / 2], rel.len());
    (rel[rel.len() / 2], rel.len())
}

#[test]
fn depth_intrinsics_and_poses_agree() {
    for (scene, camera) in [
        (SceneKind::Room, CameraKind::HalfSphere),
        (SceneKind::PlantFactory, CameraKind::WheeledFast),
        (SceneKind::Room, CameraKind::Rpy),
    ] {
        let dir = tempfile::tempdir().unwrap();
        generate(&config(scene, camera, AgentsKind::Walking, 3), dir.path());
        // Frames 3 k lie exactly on the 100 Hz ground-truth grid.
        for (a, b) in [(0, 15), (6, 30), (30, 3)] {
            let (median, n) = reprojection_error(dir.path(), a, b);
            assert!(n > 400, "{scene:?} {camera:?} {a}->{b}: only {n} comparable pixels");
            // Sensor noise alone (1.5 mm x z^2 in both frames, 0.2 mm steps) gives about 0.4% at 3 m.
            assert!(
                median < 0.008,
                "{scene:?} {camera:?} {a}->{b}: median relative depth difference {median}"
            );
        }
    }
}

#[test]
fn labels_box_exactly_the_visible_agent_pixels() {
    let dir = tempfile::tempdir().unwrap();
    generate(
        &config(SceneKind::PlantFactory, CameraKind::Xyz, AgentsKind::Walking, 5),
        dir.path(),
    );
    let classes: BTreeMap<u16, u8> = std::fs::read_to_string(dir.path().join("instances.txt"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            (f[0].parse().unwrap(), f[1].parse().unwrap())
        })
        .collect();
    let mut labelled = 0;
    for entry in std::fs::read_dir(dir.path().join("masks")).unwrap() {
        let path = entry.unwrap().path();
        let (w, h, mask) = read_mask(&path);
        let mut boxes: BTreeMap<u16, (usize, usize, usize, usize, usize)> = BTreeMap::new();
        for y in 0..h {
            for x in 0..w {
                let id = mask[y * w + x];
                if id != 0 {
                    let b = boxes.entry(id).or_insert((x, y, x, y, 0));
                    *b = (b.0.min(x), b.1.min(y), b.2.max(x), b.3.max(y), b.4 + 1);
                }
            }
        }
        let mut expected: Vec<String> = boxes
            .iter()
            .filter(|(_, b)| b.4 >= gy_sim::labels::MIN_LABEL_PIXELS)
            .map(|(id, b)| {
                let (cx, cy) = (
                    (b.0 + b.2 + 1) as f64 / 2.0 / w as f64,
                    (b.1 + b.3 + 1) as f64 / 2.0 / h as f64,
                );
                let (bw, bh) = ((b.2 + 1 - b.0) as f64 / w as f64, (b.3 + 1 - b.1) as f64 / h as f64);
                format!("{} {cx:.6} {cy:.6} {bw:.6} {bh:.6}", classes[id])
            })
            .collect();
        let stem = path.file_stem().unwrap().to_string_lossy().into_owned();
        let mut got: Vec<String> = std::fs::read_to_string(dir.path().join(format!("labels/{stem}.txt")))
            .unwrap()
            .lines()
            .map(String::from)
            .collect();
        expected.sort();
        got.sort();
        assert_eq!(got, expected, "frame {stem}");
        labelled += got.len();
    }
    assert!(labelled > 31, "agents are in view: {labelled} labels in 31 frames");
}

#[test]
fn visibility_files_follow_the_labels_and_tell_occluded_from_whole_objects() {
    let spec = |visibility| gy_sim::DatasetSpec {
        seed: 3,
        images: 40,
        worlds: 4,
        width: 320,
        height: 240,
        visibility,
    };
    let (with, without) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    gy_sim::write_detection_dataset(&spec(true), with.path(), &|_| {}).unwrap();
    gy_sim::write_detection_dataset(&spec(false), without.path(), &|_| {}).unwrap();
    // The extra files change nothing else, and are only written when asked for.
    let (a, b) = (all_files(with.path()), all_files(without.path()));
    let shared: BTreeMap<_, _> = a
        .iter()
        .filter(|(k, _)| !k.starts_with("visibility/") && !k.ends_with("data.yaml"))
        .collect();
    let plain: BTreeMap<_, _> = b.iter().filter(|(k, _)| !k.ends_with("data.yaml")).collect();
    assert_eq!(shared, plain);
    assert!(!without.path().join("visibility").exists());
    let (mut labels, mut occluded, mut whole, mut truncated) = (0, 0, 0, 0);
    let numbers = |bytes: &[u8]| -> Vec<Vec<f64>> {
        String::from_utf8_lossy(bytes)
            .lines()
            .map(|l| l.split_whitespace().map(|v| v.parse().unwrap()).collect())
            .collect()
    };
    for (name, bytes) in a.iter().filter(|(k, _)| k.starts_with("labels/")) {
        let boxes = numbers(bytes);
        let vis_name = name.replacen("labels/", "visibility/", 1);
        let vis = numbers(&a[&vis_name]);
        assert_eq!(vis.len(), boxes.len(), "{vis_name}: a line per label");
        for (v, b) in vis.iter().zip(&boxes) {
            let (share, visible, silhouette, in_frame, projected) = (v[0], v[1], v[2], v[3], v[4]);
            assert!(
                visible >= gy_sim::labels::MIN_LABEL_PIXELS as f64 && visible <= silhouette,
                "{vis_name}: {v:?}"
            );
            assert!(silhouette <= projected, "{vis_name}: {v:?}");
            assert!((share - visible / silhouette).abs() < 1e-4, "{vis_name}: {v:?}");
            assert!((in_frame - silhouette / projected).abs() < 1e-4, "{vis_name}: {v:?}");
            // An object whose box touches no border is wholly in the image.
            let (x0, x1) = ((b[1] - b[3] / 2.0) * 320.0, (b[1] + b[3] / 2.0) * 320.0);
            let (y0, y1) = ((b[2] - b[4] / 2.0) * 240.0, (b[2] + b[4] / 2.0) * 240.0);
            if x0 > 0.5 && y0 > 0.5 && x1 < 319.5 && y1 < 239.5 && share > 0.99 {
                assert!(in_frame > 0.999, "{vis_name}: {v:?} in {b:?}");
            }
            truncated += usize::from(in_frame < 0.5);
            // The visible pixels lie in the label's box.
            assert!(
                visible <= (b[3] * 320.0 * b[4] * 240.0).round(),
                "{vis_name}: {v:?} in {b:?}"
            );
            occluded += usize::from(share < 0.5);
            whole += usize::from(share > 0.99);
        }
        labels += boxes.len();
    }
    assert!(labels > 80, "{labels} labels");
    assert!(
        occluded > 0 && whole > 0 && truncated > 0,
        "{occluded} half-hidden, {whole} whole, {truncated} half out of the image, of {labels}"
    );
}

fn all_files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(dir).unwrap().to_string_lossy().into_owned(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

#[test]
fn generation_is_bit_identical_and_seeds_differ() {
    let cfg = config(SceneKind::Room, CameraKind::Handheld, AgentsKind::Sitting, 9);
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    generate(&cfg, a.path());
    generate(&cfg, b.path());
    generate(&SimConfig { seed: 10, ..cfg }, c.path());
    let (fa, fb, fc) = (all_files(a.path()), all_files(b.path()), all_files(c.path()));
    assert_eq!(
        fa.len(),
        4 * 31 + 7,
        "rgb, depth, masks, labels per frame + lists, ground truth, settings, instances, cloud"
    );
    assert!(fa == fb, "same arguments, same bytes");
    assert!(
        fa.iter().any(|(k, v)| fc.get(k) != Some(v)),
        "another seed, another sequence"
    );
}

#[test]
fn wheeled_camera_height_and_groundtruth_rate() {
    let dir = tempfile::tempdir().unwrap();
    generate(
        &config(SceneKind::PlantFactory, CameraKind::WheeledSlow, AgentsKind::None, 1),
        dir.path(),
    );
    let seq = TumSequence::open(dir.path(), SequenceOptions::default()).unwrap();
    let gt = seq.groundtruth.unwrap();
    assert_eq!(gt.len(), 101, "1 s at 100 Hz");
    assert!(gt.poses.iter().all(|p| (p.translation.vector.z - 0.35).abs() < 1e-9));
    let s = Settings::load(dir.path().join("settings.yaml")).unwrap();
    assert_eq!((s.camera.width, s.camera.height), (320, 240));
    assert!((s.camera.fx - 535.4 / 2.0).abs() < 1e-9);
    // A quarter of the 640x480 area: TUM's floor of 1000 features, not a quarter of 1500.
    assert_eq!(s.orb.n_features, 1000);
    assert_eq!(gy_sim::sequence::sim_features(640, 480), gy_sim::sequence::SIM_FEATURES);
    assert_eq!(
        gy_sim::sequence::sim_features(1280, 960),
        4 * gy_sim::sequence::SIM_FEATURES
    );
    let pcd = std::fs::read(dir.path().join("scene_static.pcd")).unwrap();
    let header = String::from_utf8_lossy(&pcd[..300]);
    assert!(
        header.contains("FIELDS x y z rgb") && header.contains("DATA binary"),
        "{header}"
    );
}

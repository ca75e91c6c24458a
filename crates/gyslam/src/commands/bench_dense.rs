//! `gyslam bench dense`: the dense mapping thread's cost per keyframe, stage by stage, on a
//! sequence with ground truth (every N-th frame a keyframe at its true pose), and the files
//! that let PCL's and OctoMap's own tools time the same work (bench/dense_vs_pcl_octomap.py):
//! the raw keyframe clouds (PCD) and the octree scans in OctoMap's reference format.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use gy_dense::backproject::{BackProjection, KeyframeImage};
use gy_dense::mapper::{keyframe_clouds, world_scan};
use gy_dense::{DenseOptions, OcTree};
use gy_io::{SequenceOptions, TumSequence};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use crate::cli::BenchDenseArgs;
use crate::exit::BadInput;

#[derive(Serialize)]
struct StageMs {
    back_project: f64,
    sor: f64,
    voxel: f64,
    octree_insert: f64,
    total: f64,
}

#[derive(Serialize)]
struct DenseBench {
    keyframes: usize,
    /// Medians per keyframe.
    points_raw: usize,
    points_after_sor: usize,
    points_local: usize,
    scan_points: usize,
    ms_per_keyframe: StageMs,
    /// Inserting every scan into a fresh octree (median over --runs).
    octree_build_ms: f64,
    octree_nodes: usize,
    /// Keyframe interval of the sequence at its frame rate with --every (ms): the time the
    /// thread has per keyframe.
    keyframe_interval_ms: f64,
}

pub fn run(args: BenchDenseArgs) -> Result<()> {
    if args.every == 0 || args.runs == 0 || args.max_keyframes == 0 {
        return Err(BadInput("--every, --runs and --max-keyframes must be at least 1".into()).into());
    }
    let settings = super::run::settings_for(&args.sequence, args.settings.as_deref())?;
    let sequence = TumSequence::open(
        &args.sequence,
        SequenceOptions {
            depth_factor: settings.depth_map_factor,
            ..SequenceOptions::default()
        },
    )?;
    let Some(gt) = &sequence.groundtruth else {
        return Err(BadInput(format!("{}: no groundtruth.txt", args.sequence.display())).into());
    };
    let th_depth = settings.bf * settings.th_depth / settings.camera.fx;
    // The mapping thread's own options and stages (`gy_dense::mapper::keyframe_clouds`).
    let options = DenseOptions {
        back_projection: BackProjection {
            max_depth: th_depth as f32,
            ..BackProjection::default()
        },
        cloud_leaf: args.leaf,
        octree_resolution: args.octree_res,
        ..DenseOptions::default()
    };
    let res = args.octree_res;
    let indices: Vec<usize> = (0..sequence.len())
        .step_by(args.every)
        .take(args.max_keyframes)
        .collect();
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let bar = ProgressBar::new(indices.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} keyframes")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    let mut tree = OcTree::new(res);
    let mut scans: Vec<(Vec<[f32; 3]>, [f32; 3])> = Vec::new();
    let mut t: [Vec<f64>; 5] = Default::default();
    let mut n: [Vec<usize>; 4] = Default::default();
    for (k, &i) in indices.iter().enumerate() {
        let frame = sequence.load_frame(i)?;
        let Some(pose) = nearest_pose(gt, frame.timestamp) else {
            bar.suspend(|| eprintln!("warning: frame {i}: no ground-truth pose within 20 ms; skipped"));
            continue;
        };
        let depth = frame.depth.to_metres();
        let (w, h) = (frame.depth.width as usize, frame.depth.height as usize);
        let image = KeyframeImage {
            width: w,
            height: h,
            rgb: frame.rgb.as_raw(),
            depth: &depth,
            boxes: &[],
        };
        let clouds = keyframe_clouds(&image, &settings.camera, &options);
        let start = Instant::now();
        let (world, origin) = world_scan(&clouds.scan, &pose);
        tree.insert_point_cloud(&world, origin, -1.0);
        let t_octree = start.elapsed().as_secs_f64() * 1e3;
        let [t_bp, t_sor, t_voxel] = clouds.ms;
        for (v, x) in t
            .iter_mut()
            .zip([t_bp, t_sor, t_voxel, t_octree, t_bp + t_sor + t_voxel + t_octree])
        {
            v.push(x);
        }
        let counts = [
            clouds.raw.len(),
            clouds.points_after_sor,
            clouds.cloud.len(),
            clouds.scan.len(),
        ];
        for (v, c) in n.iter_mut().zip(counts) {
            v.push(c);
        }
        let raw = clouds.raw;
        if let Some(dir) = &args.out {
            gy_dense::write_pcd(dir.join(format!("raw_{k:03}.pcd")), &raw)?;
        }
        scans.push((world, origin));
        bar.inc(1);
    }
    bar.finish_and_clear();
    if scans.is_empty() {
        return Err(BadInput(format!(
            "{}: no frame with a ground-truth pose",
            args.sequence.display()
        ))
        .into());
    }
    let mut build = Vec::new();
    let mut nodes = 0;
    for _ in 0..args.runs {
        let start = Instant::now();
        let mut fresh = OcTree::new(res);
        for (points, origin) in &scans {
            fresh.insert_point_cloud(points, *origin, -1.0);
        }
        build.push(start.elapsed().as_secs_f64() * 1e3);
        nodes = fresh.size();
    }
    if let Some(dir) = &args.out {
        write_scans(&dir.join("scans.txt"), res, &scans)?;
    }
    let result = DenseBench {
        keyframes: scans.len(),
        points_raw: median_usize(&mut n[0]),
        points_after_sor: median_usize(&mut n[1]),
        points_local: median_usize(&mut n[2]),
        scan_points: median_usize(&mut n[3]),
        ms_per_keyframe: StageMs {
            back_project: median(&mut t[0]),
            sor: median(&mut t[1]),
            voxel: median(&mut t[2]),
            octree_insert: median(&mut t[3]),
            total: median(&mut t[4]),
        },
        octree_build_ms: median(&mut build),
        octree_nodes: nodes,
        keyframe_interval_ms: 1e3 * args.every as f64 / settings.fps,
    };
    if args.json {
        println!("{}", serde_json::to_string(&result)?);
    } else {
        let s = &result.ms_per_keyframe;
        println!(
            "{} keyframes ({} raw points, {} after SOR, {} local, {} scan, medians): {:.1} ms/keyframe = back-projection {:.1} + SOR {:.1} + voxel {:.1} + octree {:.1}; keyframe interval {:.0} ms; octree build {:.1} ms ({} nodes)",
            result.keyframes,
            result.points_raw,
            result.points_after_sor,
            result.points_local,
            result.scan_points,
            s.total,
            s.back_project,
            s.sor,
            s.voxel,
            s.octree_insert,
            result.keyframe_interval_ms,
            result.octree_build_ms,
            result.octree_nodes
        );
    }
    Ok(())
}

/// The ground-truth pose (camera-to-world) nearest to `stamp`, within 20 ms.
fn nearest_pose(gt: &gy_io::Trajectory, stamp: f64) -> Option<gy_geom::Se3> {
    let i = gt.stamps.partition_point(|&s| s < stamp);
    [i.wrapping_sub(1), i]
        .into_iter()
        .filter(|&j| j < gt.stamps.len())
        .min_by(|&a, &b| (gt.stamps[a] - stamp).abs().total_cmp(&(gt.stamps[b] - stamp).abs()))
        .filter(|&j| (gt.stamps[j] - stamp).abs() <= 0.02)
        .map(|j| gt.poses[j])
}

/// The scans in tests/octomap/reference.cpp's format; `{:e}` is the shortest text that reads
/// back as the same f32, so OctoMap inserts exactly our points.
fn write_scans(path: &Path, res: f64, scans: &[(Vec<[f32; 3]>, [f32; 3])]) -> Result<()> {
    let mut text = format!("res {res}\n");
    for (points, o) in scans {
        writeln!(text, "scan {:e} {:e} {:e} -1 {}", o[0], o[1], o[2], points.len())?;
        for p in points {
            writeln!(text, "{:e} {:e} {:e}", p[0], p[1], p[2])?;
        }
    }
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

fn median_usize(v: &mut [usize]) -> usize {
    v.sort_unstable();
    v.get(v.len() / 2).copied().unwrap_or(0)
}

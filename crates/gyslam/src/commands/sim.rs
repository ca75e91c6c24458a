//! `gyslam sim` and `gyslam sim suite`.

use crate::cli::{
    AgentsArg, CameraArg, DepthModelArg, SceneArg, SimArgs, SimCommand, SimSequenceArgs, TextureFilterArg,
};
use crate::exit::BadInput;
use anyhow::{Context, Result};
use gy_sim::{write_sequence, AgentsKind, CameraKind, SceneKind, SimConfig};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::Path;
use std::time::Instant;

pub fn run(args: SimArgs) -> Result<()> {
    match args.command {
        Some(SimCommand::Suite {
            out,
            frames,
            seed,
            depth_model: model,
            texture_filter: filter,
            depth_edge_dropout,
        }) => suite(
            &out,
            frames,
            seed,
            depth_model(model),
            texture_filter(filter),
            depth_edge_dropout,
        ),
        Some(SimCommand::DetectionDataset {
            seed,
            images,
            worlds,
            size,
            visibility,
            out,
        }) => {
            let (width, height) = parse_size(&size)?;
            let spec = gy_sim::DatasetSpec {
                seed,
                images,
                worlds,
                width,
                height,
                visibility,
            };
            detection_dataset(&spec, &out)
        }
        None => {
            let out = args
                .sequence
                .out
                .clone()
                .ok_or_else(|| BadInput("--out DIR is required".into()))?;
            let cfg = config(&args.sequence)?;
            generate(&cfg, &out, &out.display().to_string())
        }
    }
}

fn parse_size(s: &str) -> Result<(u32, u32)> {
    let bad = || BadInput(format!("--size must be WIDTHxHEIGHT (e.g. 640x480), got `{s}`"));
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    Ok((
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    ))
}

fn config(a: &SimSequenceArgs) -> Result<SimConfig> {
    let (width, height) = parse_size(&a.size)?;
    Ok(SimConfig {
        scene: match a.scene {
            SceneArg::Room => SceneKind::Room,
            SceneArg::PlantFactory => SceneKind::PlantFactory,
        },
        camera: match a.camera {
            CameraArg::Xyz => CameraKind::Xyz,
            CameraArg::Rpy => CameraKind::Rpy,
            CameraArg::Halfsphere => CameraKind::HalfSphere,
            CameraArg::Static => CameraKind::Static,
            CameraArg::WheeledSlow => CameraKind::WheeledSlow,
            CameraArg::WheeledFast => CameraKind::WheeledFast,
            CameraArg::Handheld => CameraKind::Handheld,
        },
        agents: match a.agents {
            AgentsArg::None => AgentsKind::None,
            AgentsArg::Sitting => AgentsKind::Sitting,
            AgentsArg::Walking => AgentsKind::Walking,
        },
        seed: a.seed,
        frames: a.frames,
        fps: a.fps,
        width,
        height,
        motion_blur: a.motion_blur,
        depth_model: depth_model(a.depth_model),
        texture_filter: texture_filter(a.texture_filter),
        edge_dropout: a.depth_edge_dropout,
    })
}

fn detection_dataset(spec: &gy_sim::DatasetSpec, out: &Path) -> Result<()> {
    let images = spec.images;
    let bar = ProgressBar::new(images as u64).with_style(
        ProgressStyle::with_template("detection dataset {bar:40} {pos}/{len} images ({per_sec}, eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let t = Instant::now();
    let labels = gy_sim::write_detection_dataset(spec, out, &|n| bar.set_position(n as u64))
        .map_err(sim_error)
        .with_context(|| format!("writing {}", out.display()))?;
    bar.finish_and_clear();
    println!(
        "{}: {images} images, {labels} labels in {:.1} s",
        out.display(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The simulator's option errors are the user's input.
fn sim_error(e: gy_sim::SimError) -> anyhow::Error {
    match e {
        gy_sim::SimError::Invalid(m) => anyhow::Error::new(BadInput(m)),
        other => anyhow::Error::new(other),
    }
}

pub(crate) fn generate(cfg: &SimConfig, out: &Path, name: &str) -> Result<()> {
    let bar = ProgressBar::new(cfg.frames as u64).with_style(
        ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} frames ({per_sec}, eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message(name.to_string());
    let t = Instant::now();
    let summary = write_sequence(cfg, out, &|n| bar.set_position(n as u64))
        .map_err(sim_error)
        .with_context(|| format!("writing {}", out.display()))?;
    bar.finish_and_clear();
    let secs = t.elapsed().as_secs_f64();
    println!(
        "{name}: {} frames, {} ground-truth poses, {} static points in {:.1} s ({:.1} frames/s)",
        summary.frames,
        summary.groundtruth_poses,
        summary.static_points,
        secs,
        summary.frames as f64 / secs
    );
    Ok(())
}

fn depth_model(arg: DepthModelArg) -> gy_sim::DepthModel {
    match arg {
        DepthModelArg::Gaussian => gy_sim::DepthModel::Gaussian,
        DepthModelArg::Kinect => gy_sim::DepthModel::Kinect,
    }
}

fn texture_filter(arg: TextureFilterArg) -> gy_sim::TextureFilter {
    match arg {
        TextureFilterArg::Bilinear => gy_sim::TextureFilter::Bilinear,
        TextureFilterArg::Mipmap => gy_sim::TextureFilter::Mipmap,
    }
}

/// The benchmark set of issue 3: TUM-like room sequences and plant-factory ones.
fn suite(
    out: &Path,
    frames: usize,
    seed: u64,
    depth_model: gy_sim::DepthModel,
    texture_filter: gy_sim::TextureFilter,
    edge_dropout: f32,
) -> Result<()> {
    use AgentsKind::*;
    use CameraKind::*;
    use SceneKind::*;
    let set = [
        ("sim_fr3_walking_xyz", Room, Xyz, Walking),
        ("sim_fr3_walking_halfsphere", Room, HalfSphere, Walking),
        ("sim_fr3_walking_rpy", Room, Rpy, Walking),
        ("sim_fr3_walking_static", Room, Static, Walking),
        ("sim_fr3_sitting_static", Room, Static, Sitting),
        ("sim_fr3_sitting_halfsphere", Room, HalfSphere, Sitting),
        ("sim_pf_wheeled_slow", PlantFactory, WheeledSlow, Walking),
        ("sim_pf_wheeled_fast", PlantFactory, WheeledFast, Walking),
        ("sim_pf_handheld", PlantFactory, Handheld, Walking),
        ("sim_static_xyz", Room, Xyz, None),
    ];
    for (k, (name, scene, camera, agents)) in set.into_iter().enumerate() {
        let cfg = SimConfig {
            scene,
            camera,
            agents,
            seed: seed.wrapping_add(k as u64),
            frames,
            fps: 30.0,
            width: 640,
            height: 480,
            motion_blur: false,
            depth_model,
            texture_filter,
            edge_dropout,
        };
        generate(&cfg, &out.join(name), name)?;
    }
    Ok(())
}

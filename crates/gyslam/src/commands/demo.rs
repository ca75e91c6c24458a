//! `gyslam demo`: the main job on an embedded default. It simulates a short RGB-D sequence of
//! the office-like room (hand-held xyz motion, no people: the detector thread is still to
//! come), runs the SLAM pipeline with dense mapping on it exactly as `gyslam run` does, and evaluates the
//! trajectory against the simulator's exact ground truth (APE after SE(3) alignment, RPE per
//! frame), with plots.

use crate::cli::{DemoArgs, RunArgs};
use crate::exit::BadInput;
use anyhow::{Context, Result};
use gy_eval::plot::{plot_result, PlotOptions};
use gy_eval::report::text_table;
use gy_eval::{Alignment, ApeOptions, DeltaUnit, RpeOptions};
use gy_io::{StampOrder, Trajectory};
use gy_sim::{AgentsKind, CameraKind, SceneKind, SimConfig};

pub fn run(args: DemoArgs) -> Result<()> {
    if args.frames < 10 {
        return Err(BadInput(format!("--frames must be at least 10, got {}", args.frames)).into());
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let sequence = args.out.join("sequence");
    let run_dir = args.out.join("run");
    println!("gyslam demo: simulating {} frames of a room (seed 0)", args.frames);
    let cfg = SimConfig {
        scene: SceneKind::Room,
        camera: CameraKind::Xyz,
        agents: AgentsKind::None,
        seed: 0,
        frames: args.frames,
        fps: 30.0,
        width: 640,
        height: 480,
        motion_blur: false,
        depth_model: gy_sim::DepthModel::Gaussian,
        texture_filter: gy_sim::TextureFilter::Bilinear,
        edge_dropout: gy_sim::sensor::DEFAULT_EDGE_DROPOUT,
    };
    super::sim::generate(&cfg, &sequence, &sequence.display().to_string())?;
    println!("running SLAM on it");
    let stats = super::run::run_sequence(&RunArgs {
        sequence: sequence.clone(),
        settings: None,
        out: run_dir.clone(),
        detector: "none".into(),
        no_dense: false,
        sequential: false,
        viewer: false,
        max_frames: None,
        no_local_ba: false,
        dynamic_filter: super::run_detections::DynamicFilter::Box,
        motion_check: false,
        dense: Default::default(),
    })?;
    println!("{}\n", serde_json::to_string(&stats)?);

    let gt_path = sequence.join("groundtruth.txt");
    let (reference, _) = Trajectory::read_tum_with(&gt_path, StampOrder::AllowRepeats)?;
    let estimate = Trajectory::read_tum(run_dir.join("trajectory.txt"))?;
    let ape = gy_eval::ape(
        &reference,
        &estimate,
        &ApeOptions {
            alignment: Alignment::Se3,
            ..Default::default()
        },
    )?;
    println!("{}", text_table(&ape));
    let rpe = gy_eval::rpe(
        &reference,
        &estimate,
        &RpeOptions {
            alignment: Alignment::Se3,
            delta: 1.0,
            delta_unit: DeltaUnit::Frames,
            ..Default::default()
        },
    )?;
    println!("{}", text_table(&rpe));
    let ape_png = args.out.join("ape.png");
    let rpe_png = args.out.join("rpe.png");
    plot_result(&ape, &ape_png, &PlotOptions::default()).context("writing the APE plot")?;
    plot_result(&rpe, &rpe_png, &PlotOptions::default()).context("writing the RPE plot")?;
    println!(
        "outputs: {} (sequence), {} (trajectory.txt, keyframes.txt, stats.json; maps in map/: cloud.pcd, cloud.ply, octree.bt, grid.pgm/.yaml, grid.png, cloud_top.png), {}, {}",
        sequence.display(),
        run_dir.display(),
        ape_png.display(),
        rpe_png.display()
    );
    Ok(())
}

//! `gyslam demo`: the main job on an embedded default. Until the SLAM pipeline lands, that is
//! the evaluation of a shipped trajectory pair (examples/demo, made by
//! scripts/make_demo_trajectories.py): APE after SE(3) alignment and RPE over 1 m of path.

use crate::cli::DemoArgs;
use anyhow::{Context, Result};
use gy_eval::plot::{plot_result, PlotOptions};
use gy_eval::report::text_table;
use gy_eval::{Alignment, ApeOptions, DeltaUnit, RpeOptions};
use gy_io::{StampOrder, Trajectory};
use std::path::Path;

const GROUNDTRUTH: &str = include_str!("../../../../examples/demo/groundtruth.txt");
const ESTIMATE: &str = include_str!("../../../../examples/demo/estimate.txt");

pub fn run(args: DemoArgs) -> Result<()> {
    let (reference, _) = Trajectory::parse_tum_with(
        GROUNDTRUTH,
        Path::new("examples/demo/groundtruth.txt"),
        StampOrder::AllowRepeats,
    )?;
    let estimate = Trajectory::parse_tum(ESTIMATE, Path::new("examples/demo/estimate.txt"))?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    println!(
        "gyslam demo: evaluating the embedded estimate ({} poses) against its ground truth ({} poses)\n",
        estimate.len(),
        reference.len()
    );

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
            delta_unit: DeltaUnit::Meters,
            ..Default::default()
        },
    )?;
    println!("{}", text_table(&rpe));

    let ape_png = args.out.join("ape.png");
    let rpe_png = args.out.join("rpe.png");
    plot_result(&ape, &ape_png, &PlotOptions::default()).context("writing the APE plot")?;
    plot_result(&rpe, &rpe_png, &PlotOptions::default()).context("writing the RPE plot")?;
    let aligned = args.out.join("estimate_aligned.txt");
    estimate.transformed(&ape.transform).write_tum(&aligned)?;
    println!(
        "wrote {}, {} and {}",
        ape_png.display(),
        rpe_png.display(),
        aligned.display()
    );
    Ok(())
}

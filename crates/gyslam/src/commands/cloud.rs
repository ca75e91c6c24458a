//! `gyslam cloud sor|voxel|info`: gy-dense's PCL-semantics filters on cloud files.

use std::time::Instant;

use anyhow::{Context, Result};
use gy_dense::{read_cloud, statistical_outlier_removal, voxel_grid, write_cloud};

use crate::cli::{CloudCommand, CloudInfoArgs, SorArgs, VoxelArgs};
use crate::exit::BadInput;

pub fn run(command: CloudCommand) -> Result<()> {
    match command {
        CloudCommand::Sor(args) => sor(args),
        CloudCommand::Voxel(args) => voxel(args),
        CloudCommand::Info(args) => info(args),
    }
}

fn sor(args: SorArgs) -> Result<()> {
    let cloud = read_cloud(&args.input)?;
    let start = Instant::now();
    let out = statistical_outlier_removal(&cloud, args.mean_k, args.std_mul)
        .with_context(|| format!("{}", args.input.display()))?;
    let ms = start.elapsed().as_secs_f64() * 1e3;
    write_cloud(&args.output, &out)?;
    eprintln!(
        "{}: {} points -> {}: {} points ({} removed) in {ms:.1} ms",
        args.input.display(),
        cloud.len(),
        args.output.display(),
        out.len(),
        cloud.len() - out.len()
    );
    report(args.json, cloud.len(), out.len(), ms)
}

/// `L` or `x,y,z`, in metres.
pub fn parse_leaf(text: &str) -> Result<[f32; 3], BadInput> {
    let values: Vec<f32> = text
        .split(',')
        .map(|v| v.trim().parse::<f32>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| BadInput(format!("--leaf '{text}': expected L or x,y,z in metres")))?;
    match values[..] {
        [l] => Ok([l; 3]),
        [x, y, z] => Ok([x, y, z]),
        _ => Err(BadInput(format!("--leaf '{text}': expected one or three values"))),
    }
}

fn voxel(args: VoxelArgs) -> Result<()> {
    let leaf = parse_leaf(&args.leaf)?;
    let cloud = read_cloud(&args.input)?;
    if cloud.bounds().is_none() {
        return Err(BadInput(format!("{}: the cloud has no finite points", args.input.display())).into());
    }
    let start = Instant::now();
    let out = voxel_grid(&cloud, leaf).with_context(|| format!("{}", args.input.display()))?;
    let ms = start.elapsed().as_secs_f64() * 1e3;
    write_cloud(&args.output, &out)?;
    eprintln!(
        "{}: {} points -> {}: {} voxels in {ms:.1} ms",
        args.input.display(),
        cloud.len(),
        args.output.display(),
        out.len()
    );
    report(args.json, cloud.len(), out.len(), ms)
}

fn report(json: bool, points_in: usize, points_out: usize, ms: f64) -> Result<()> {
    if json {
        let v = serde_json::json!({"points_in": points_in, "points_out": points_out, "ms": ms});
        println!("{}", serde_json::to_string(&v)?);
    }
    Ok(())
}

fn info(args: CloudInfoArgs) -> Result<()> {
    let cloud = read_cloud(&args.input)?;
    let bounds = cloud.bounds();
    if args.json {
        let json = serde_json::json!({
            "points": cloud.len(),
            "colored": cloud.colors.is_some(),
            "min": bounds.map(|b| b.0),
            "max": bounds.map(|b| b.1),
        });
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else {
        println!(
            "{}: {} points{}",
            args.input.display(),
            cloud.len(),
            if cloud.colors.is_some() { ", coloured" } else { "" }
        );
        if let Some((lo, hi)) = bounds {
            println!("bounds: {lo:?} .. {hi:?}");
        }
    }
    Ok(())
}

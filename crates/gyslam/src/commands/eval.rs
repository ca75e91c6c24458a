//! `gyslam eval ape|rpe`.

use crate::cli::{ApeArgs, CommonEvalArgs, DeltaUnitArg, EvalCommand, PlotModeArg, RelationArg, RpeArgs};
use crate::exit::BadInput;
use anyhow::{Context, Result};
use gy_eval::plot::{plot_result, PlotMode, PlotOptions};
use gy_eval::report::{text_table, JsonReport};
use gy_eval::{Alignment, ApeOptions, DeltaUnit, EvalResult, PoseRelation, RpeOptions, SyncOptions};
use gy_io::{StampOrder, Trajectory};
use std::path::Path;

pub fn run(command: EvalCommand) -> Result<()> {
    match command {
        EvalCommand::Ape(args) => ape(args),
        EvalCommand::Rpe(args) => rpe(args),
        EvalCommand::Map(args) => super::eval_map::run(args),
        EvalCommand::Cloud(args) => super::eval_cloud::run(args),
    }
}

fn relation(r: RelationArg) -> PoseRelation {
    match r {
        RelationArg::Trans => PoseRelation::TranslationPart,
        RelationArg::AngleDeg => PoseRelation::RotationAngleDeg,
        RelationArg::AngleRad => PoseRelation::RotationAngleRad,
    }
}

/// Read the reference (repeated stamps allowed, with a warning) and the estimate (strict).
pub fn read_pair(reference: &Path, estimate: &Path) -> Result<(Trajectory, Trajectory)> {
    let (r, repeated) =
        Trajectory::read_tum_with(reference, StampOrder::AllowRepeats).context("reading the reference")?;
    if let Some(first) = repeated.first() {
        eprintln!(
            "warning: {}: {} pose(s) repeat the previous timestamp (first at line {first}); kept, as evo does",
            reference.display(),
            repeated.len()
        );
    }
    let e = Trajectory::read_tum(estimate).context("reading the estimate")?;
    Ok((r, e))
}

fn sync_options(c: &CommonEvalArgs) -> Result<SyncOptions> {
    if !c.t_max_diff.is_finite() || c.t_max_diff < 0.0 {
        return Err(BadInput(format!(
            "--t-max-diff must be a non-negative number, got {}",
            c.t_max_diff
        ))
        .into());
    }
    if !c.t_offset.is_finite() {
        return Err(BadInput(format!("--t-offset must be a finite number, got {}", c.t_offset)).into());
    }
    Ok(SyncOptions {
        max_diff: c.t_max_diff,
        offset: c.t_offset,
    })
}

/// The alignment the flags ask for (`--align-origin` takes precedence over `-a` / `-s`).
fn alignment(c: &CommonEvalArgs) -> Alignment {
    if c.align_origin {
        Alignment::Origin
    } else {
        Alignment::from_flags(c.align, c.correct_scale)
    }
}

fn ape(args: ApeArgs) -> Result<()> {
    let c = &args.common;
    let (reference, estimate) = read_pair(&c.reference, &c.estimate)?;
    let opts = ApeOptions {
        sync: sync_options(c)?,
        alignment: alignment(c),
        relation: relation(c.relation),
    };
    let result = with_alignment_hint(gy_eval::ape(&reference, &estimate, &opts), "APE")?;
    finish(&result, c, &estimate)
}

fn rpe(args: RpeArgs) -> Result<()> {
    let c = &args.common;
    let (reference, estimate) = read_pair(&c.reference, &c.estimate)?;
    let opts = RpeOptions {
        sync: sync_options(c)?,
        alignment: alignment(c),
        relation: relation(c.relation),
        delta: args.delta,
        delta_unit: match args.delta_unit {
            DeltaUnitArg::F => DeltaUnit::Frames,
            DeltaUnitArg::M => DeltaUnit::Meters,
        },
        all_pairs: args.all_pairs,
        pairs_from_reference: args.pairs_from_reference,
        ..RpeOptions::default()
    };
    let result = with_alignment_hint(gy_eval::rpe(&reference, &estimate, &opts), "RPE")?;
    finish(&result, c, &estimate)
}

/// `what`'s error, with the way out where the alignment is degenerate: the camera centres of a
/// straight drive or of a rotation on the spot (TUM's rpy) do not determine a rotation, and
/// evo's answer is the same, aligning the first poses instead.
fn with_alignment_hint(r: Result<EvalResult, gy_eval::EvalError>, what: &str) -> Result<EvalResult> {
    match r {
        Err(e @ gy_eval::EvalError::Alignment(_)) => Err(anyhow::Error::new(e).context(format!(
            "{what}: the positions (a straight line, a rotation on the spot) do not determine an \
             SE(3) alignment; align the first poses with --align-origin (evo's --align_origin)"
        ))),
        r => r.with_context(|| what.to_string()),
    }
}

/// Print the result and write the optional plot and aligned trajectory.
pub fn finish(result: &EvalResult, c: &CommonEvalArgs, estimate: &Trajectory) -> Result<()> {
    if c.json {
        println!("{}", serde_json::to_string(&JsonReport::new(result))?);
    } else {
        print!("{}", text_table(result));
    }
    if let Some(path) = &c.plot {
        let mode = match c.plot_mode {
            PlotModeArg::Auto => PlotMode::Auto,
            PlotModeArg::Xy => PlotMode::Xy,
            PlotModeArg::Xz => PlotMode::Xz,
            PlotModeArg::Yz => PlotMode::Yz,
        };
        plot_result(
            result,
            path,
            &PlotOptions {
                mode,
                ..Default::default()
            },
        )
        .context("writing the plot")?;
    }
    if let Some(path) = &c.save_aligned {
        estimate
            .transformed(&result.transform)
            .write_tum(path)
            .context("saving the aligned estimate")?;
    }
    Ok(())
}

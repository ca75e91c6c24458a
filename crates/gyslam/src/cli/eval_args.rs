//! `gyslam eval`'s arguments: trajectories as evo_ape / evo_rpe take them, detection mAP, and
//! dense-cloud accuracy.

use clap::{Args, Subcommand, ValueEnum};
use std::path::PathBuf;

#[derive(Debug, Subcommand)]
pub enum EvalCommand {
    /// Absolute pose error (evo_ape). evo's own spellings of the flags (`--align_origin`,
    /// `--t_max_diff`, `--pose_relation`, ...) are accepted too, so evo command lines carry over.
    Ape(ApeArgs),
    /// Relative pose error (evo_rpe). evo's own spellings of the flags (`--delta_unit`,
    /// `--all_pairs`, `--t_max_diff`, ...) are accepted too.
    Rpe(RpeArgs),
    /// Detection mAP@0.5 and mAP@0.5:0.95 as YOLOv5's val.py computes them.
    Map(MapArgs),
    /// Dense-cloud accuracy: the share of points within a distance of a reference surface,
    /// after the SE(3) alignment of the estimated trajectory to the ground truth.
    Cloud(CloudEvalArgs),
}

#[derive(Debug, Args)]
pub struct CloudEvalArgs {
    /// The estimated cloud (PCD or PLY), e.g. OUT/map/cloud.pcd of `gyslam run`.
    #[arg(long, value_name = "FILE")]
    pub cloud: PathBuf,
    /// The reference surface as a dense cloud (PCD or PLY), e.g. the simulator's
    /// scene_static.pcd, in the ground truth's frame.
    #[arg(long, value_name = "FILE")]
    pub reference: PathBuf,
    /// The trajectory the cloud was built with (TUM); with --gt, the cloud is moved by the
    /// SE(3) alignment of this trajectory to the ground truth (Umeyama over the camera centres
    /// and their axes' tips 1 m out, so rotation-only and static cameras align too).
    #[arg(long, value_name = "FILE", requires = "gt")]
    pub est: Option<PathBuf>,
    /// Ground-truth trajectory (TUM).
    #[arg(long, value_name = "FILE", requires = "est")]
    pub gt: Option<PathBuf>,
    /// A point within this distance of the reference is accurate (m).
    #[arg(long, default_value_t = 0.05, value_name = "M")]
    pub threshold: f64,
    /// Print one JSON object (points, within, fraction_within, threshold, mean, median, p95,
    /// max, aligned, ape_rmse).
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct MapArgs {
    /// Folder of YOLO label files (`class cx cy w h`, normalised), one per image.
    #[arg(long, value_name = "GT_DIR")]
    pub labels: PathBuf,
    /// Folder of prediction files as detect.py --save-txt --save-conf writes them
    /// (`class cx cy w h conf`); an image without a file has no predictions.
    #[arg(long, value_name = "PRED_DIR")]
    pub pred: PathBuf,
    /// data.yaml whose `names` label the classes.
    #[arg(long, value_name = "DATA.yaml")]
    pub names: Option<PathBuf>,
    /// Print {"map50","map","per_class":[{"class","p","r","ap50","ap"}]} (+ "mp","mr").
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RelationArg {
    /// Translation part (m).
    Trans,
    /// Rotation angle (degrees).
    #[value(name = "angle_deg")]
    AngleDeg,
    /// Rotation angle (radians).
    #[value(name = "angle_rad")]
    AngleRad,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DeltaUnitArg {
    /// Frames (poses) apart.
    F,
    /// Metres of travelled path apart.
    M,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PlotModeArg {
    Auto,
    Xy,
    Xz,
    Yz,
}

/// Options shared by `eval ape` and `eval rpe`.
#[derive(Debug, Args)]
pub struct CommonEvalArgs {
    /// Reference trajectory (TUM format); repeated timestamps, as in TUM ground truth, are kept.
    #[arg(value_name = "REF")]
    pub reference: PathBuf,
    /// Estimated trajectory (TUM format, strictly increasing timestamps).
    #[arg(value_name = "EST")]
    pub estimate: PathBuf,
    /// Align the estimate to the reference (SE(3) Umeyama; with -s: Sim(3)).
    #[arg(short = 'a', long)]
    pub align: bool,
    /// Correct the scale (with -a: Sim(3) alignment; alone: scale only).
    #[arg(short = 's', long, alias = "correct_scale")]
    pub correct_scale: bool,
    /// Move the estimate's first pose onto the reference's first pose (evo's --align_origin;
    /// for pure rotations, where -a is degenerate).
    #[arg(long, alias = "align_origin", conflicts_with_all = ["align", "correct_scale"])]
    pub align_origin: bool,
    /// Pose relation the error is computed on.
    #[arg(short = 'r', long, alias = "pose_relation", value_enum, default_value = "trans")]
    pub relation: RelationArg,
    /// Maximum timestamp difference for associating poses (s).
    #[arg(long, alias = "t_max_diff", value_name = "S", default_value_t = gy_eval::sync::DEFAULT_T_MAX_DIFF, allow_negative_numbers = true)]
    pub t_max_diff: f64,
    /// Offset added to the estimate's timestamps for association (s).
    #[arg(
        long,
        alias = "t_offset",
        value_name = "S",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub t_offset: f64,
    /// Print one JSON object (rmse, mean, median, std, min, max, sse, pairs, ...) instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Write a PNG plot: trajectories coloured by error, and the error over time.
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
    /// Which axes the trajectory plot shows.
    #[arg(long, alias = "plot_mode", value_enum, default_value = "auto")]
    pub plot_mode: PlotModeArg,
    /// Write the whole estimate, transformed by the alignment, as a TUM file.
    #[arg(long, value_name = "FILE")]
    pub save_aligned: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct ApeArgs {
    #[command(flatten)]
    pub common: CommonEvalArgs,
}

#[derive(Debug, Args)]
pub struct RpeArgs {
    #[command(flatten)]
    pub common: CommonEvalArgs,
    /// Distance between the poses of a pair, in --delta-unit.
    #[arg(short = 'd', long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub delta: f64,
    /// Unit of --delta: f (frames) or m (metres of travelled path).
    #[arg(short = 'u', long, alias = "delta_unit", value_enum, default_value = "f")]
    pub delta_unit: DeltaUnitArg,
    /// Use all pairs at distance delta, not only consecutive ones.
    #[arg(long, alias = "all_pairs")]
    pub all_pairs: bool,
    /// Choose the pairs on the reference's poses (evo's default: the estimate's).
    #[arg(long, alias = "pairs_from_reference")]
    pub pairs_from_reference: bool,
}

//! Command-line interface definitions (clap).

use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

mod eval_args;
pub use eval_args::*;

#[derive(Debug, Parser)]
#[command(
    name = "gyslam",
    version,
    about = "Dynamic-scene semantic RGB-D SLAM (GY-SLAM) and its evaluation tools"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Evaluate an estimated trajectory against a reference, as evo does.
    Eval {
        #[command(subcommand)]
        metric: EvalCommand,
    },
    /// The demo: simulate a short RGB-D sequence, run SLAM on it, evaluate against ground truth.
    Demo(DemoArgs),
    /// ORB features.
    Orb {
        #[command(subcommand)]
        command: OrbCommand,
    },
    /// Synthetic dynamic RGB-D sequences with exact ground truth (TUM layout).
    Sim(SimArgs),
    /// The GY detector and its YOLOv5-family relatives: detect objects in images.
    Detect(DetectArgs),
    /// Train a YOLOv5-family detector (the GY network by default) with yolov5's recipe.
    Train(TrainArgs),
    /// Validate a detector on a dataset's val split (mAP as yolov5's val.py).
    Val(ValArgs),
    /// Run RGB-D SLAM on a sequence (TUM layout): trajectory, keyframes, statistics.
    Run(RunArgs),
    /// Point-cloud tools with PCL's semantics: statistical outlier removal, voxel grid, info.
    Cloud {
        #[command(subcommand)]
        command: CloudCommand,
    },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        command: BenchCommand,
    },
}

#[derive(Debug, Subcommand)]
pub enum CloudCommand {
    /// Statistical outlier removal (pcl::StatisticalOutlierRemoval): a point goes when its mean
    /// distance to its K nearest neighbours exceeds mean + S x stddev over all points.
    Sor(SorArgs),
    /// Voxel grid down-sampling (pcl::VoxelGrid): one point per voxel, at its points' centroid.
    Voxel(VoxelArgs),
    /// Point count, bounds and fields of a cloud.
    Info(CloudInfoArgs),
}

#[derive(Debug, Args)]
pub struct SorArgs {
    /// Input cloud (.pcd or .ply).
    pub input: PathBuf,
    /// Output cloud (.pcd or .ply).
    pub output: PathBuf,
    /// Neighbours a point's mean distance is taken over (PCL's setMeanK).
    #[arg(long, default_value_t = 50)]
    pub mean_k: usize,
    /// Threshold in standard deviations above the mean (PCL's setStddevMulThresh; negative
    /// values are allowed, as in PCL, and keep fewer points than the mean).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub std_mul: f64,
    /// Print {"points_in","points_out","ms"} (ms: the filter alone, without file I/O).
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct VoxelArgs {
    /// Input cloud (.pcd or .ply).
    pub input: PathBuf,
    /// Output cloud (.pcd or .ply).
    pub output: PathBuf,
    /// Voxel side in metres: one value, or x,y,z.
    #[arg(long, default_value = "0.01")]
    pub leaf: String,
    /// Print {"points_in","points_out","ms"} (ms: the filter alone, without file I/O).
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct CloudInfoArgs {
    pub input: PathBuf,
    /// Print {"points","colored","min","max"}.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SceneArg {
    Room,
    PlantFactory,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CameraArg {
    Xyz,
    Rpy,
    Halfsphere,
    Static,
    WheeledSlow,
    WheeledFast,
    Handheld,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AgentsArg {
    None,
    Sitting,
    Walking,
}

/// How the simulated sensor measures depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DepthModelArg {
    /// Gaussian noise in depth, 1.5 mm x z^2 (the suite's model).
    Gaussian,
    /// As a Kinect v1: depth from a disparity quantised to 1/8 pixel (steps of 7 cm at 5 m), with
    /// the same noise at 1 m, half of it correlated over 8-pixel patches, read out to 9.5 m.
    Kinect,
}

/// How the simulated camera's pixels sample the surfaces' textures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TextureFilterArg {
    /// One bilinear lookup at each pixel's centre (the suite's renderer): far surfaces alias.
    Bilinear,
    /// Trilinear mip-mapping by each pixel's footprint: a pixel sees the average of the
    /// texture under it, as a real lens and pixel do, so far surfaces do not alias.
    Mipmap,
}

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct SimArgs {
    #[command(subcommand)]
    pub command: Option<SimCommand>,
    #[command(flatten)]
    pub sequence: SimSequenceArgs,
}

#[derive(Debug, Args)]
pub struct SimSequenceArgs {
    /// Scene: an office-like room or a plant-factory aisle.
    #[arg(long, value_enum, default_value = "room")]
    pub scene: SceneArg,
    /// Camera motion (TUM-like, or the transport robot's).
    #[arg(long, value_enum, default_value = "xyz")]
    pub camera: CameraArg,
    /// Moving people (and robots in the plant factory).
    #[arg(long, value_enum, default_value = "walking")]
    pub agents: AgentsArg,
    /// Seed: the same arguments give bit-identical files.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Number of frames.
    #[arg(long, default_value_t = 900)]
    pub frames: usize,
    /// Frame rate.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// Image size WIDTHxHEIGHT.
    #[arg(long, default_value = "640x480")]
    pub size: String,
    /// Output folder (TUM RGB-D layout).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Motion blur: colour averaged over a shutter of half the frame interval.
    #[arg(long)]
    pub motion_blur: bool,
    /// How the sensor measures depth.
    #[arg(long, value_enum, default_value = "gaussian")]
    pub depth_model: DepthModelArg,
    /// How pixels sample the textures.
    #[arg(long, value_enum, default_value = "bilinear")]
    pub texture_filter: TextureFilterArg,
    /// The share (0-1) of pixels beside a depth discontinuity that read no depth. The suite's
    /// 0.7 loses 40% of the readings within 2 pixels of a silhouette; a real TUM fr3 frame
    /// loses 4%, which 0.05 reproduces.
    #[arg(long, default_value_t = gy_sim::sensor::DEFAULT_EDGE_DROPOUT, value_parser = share)]
    pub depth_edge_dropout: f32,
}

/// A share between 0 and 1.
fn share(text: &str) -> Result<f32, String> {
    match text.parse::<f32>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("{text:?} is not a share between 0 and 1")),
    }
}

#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// The benchmark set: ten sequences (room and plant-factory, static to walking).
    Suite {
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Frames per sequence (default 30 s at 30 FPS).
        #[arg(long, default_value_t = 900)]
        frames: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// How the sensor measures depth, in every sequence.
        #[arg(long, value_enum, default_value = "gaussian")]
        depth_model: DepthModelArg,
        /// How pixels sample the textures, in every sequence.
        #[arg(long, value_enum, default_value = "bilinear")]
        texture_filter: TextureFilterArg,
        /// The share of pixels beside a depth discontinuity that read no depth, in every
        /// sequence (see `gyslam sim --help`).
        #[arg(long, default_value_t = gy_sim::sensor::DEFAULT_EDGE_DROPOUT, value_parser = share)]
        depth_edge_dropout: f32,
    },
    /// A YOLO dataset of person / robot / package (images/, labels/, data.yaml).
    DetectionDataset {
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Number of images (a tenth go to the validation split).
        #[arg(long)]
        images: usize,
        /// Worlds the images are drawn from in turn (scene and agent layout alternate; each world
        /// has its own people, robots and clutter): more worlds, more distinct people.
        #[arg(long, default_value_t = gy_sim::DEFAULT_WORLDS)]
        worlds: usize,
        /// Image size WIDTHxHEIGHT.
        #[arg(long, default_value = "640x480")]
        size: String,
        /// Also write visibility/{train,val}/<stem>.txt: per label line, `share visible
        /// silhouette in_frame projected` (the visible share of the object's unoccluded
        /// silhouette in the image; the share of its projection inside the image; pixels), for
        /// results by occlusion and truncation (bench/map_by_visibility.py).
        #[arg(long)]
        visibility: bool,
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
}

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct DetectArgs {
    #[command(subcommand)]
    pub command: Option<DetectCommand>,
    #[command(flatten)]
    pub run: DetectRunArgs,
}

#[derive(Debug, Args)]
pub struct DetectRunArgs {
    /// A shipped model name or a YOLOv5 model YAML file (default: the weights' metadata, else gy).
    #[arg(long, value_name = "NAME|FILE.yaml")]
    pub model: Option<String>,
    /// Number of classes (overrides the YAML's nc).
    #[arg(long)]
    pub nc: Option<usize>,
    /// Weights (safetensors with PyTorch state-dict names; default: the shipped
    /// models/gy-sim.safetensors).
    #[arg(long, value_name = "W.safetensors")]
    pub weights: Option<PathBuf>,
    /// An image or a folder of images.
    #[arg(long, value_name = "IMG|DIR")]
    pub source: Option<PathBuf>,
    /// Inference size (longest side, a multiple of 32; default: the weights' training size,
    /// else 640).
    #[arg(long)]
    pub imgsz: Option<usize>,
    /// Confidence threshold.
    #[arg(long, default_value_t = 0.25)]
    pub conf: f32,
    /// IoU threshold of the non-maximum suppression.
    #[arg(long, default_value_t = 0.45)]
    pub iou: f32,
    /// Keep at most this many detections per image.
    #[arg(long, default_value_t = 300)]
    pub max_det: usize,
    /// Folder for annotated images.
    #[arg(long, value_name = "DIR")]
    pub save: Option<PathBuf>,
    /// Arithmetic of the convolutions' products.
    #[arg(long, value_enum, default_value = "fp32")]
    pub precision: Precision,
    /// Print the detections as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Subcommand)]
pub enum DetectCommand {
    /// Raw head outputs (p3, p4, p5) of the tensor `images` of a safetensors file, in the layout
    /// of yolov5's Detect in training mode: a debugging aid for comparing with PyTorch.
    Raw {
        #[arg(long, value_name = "NAME|FILE.yaml")]
        model: String,
        #[arg(long)]
        nc: Option<usize>,
        #[arg(long, value_name = "W.safetensors")]
        weights: PathBuf,
        #[arg(long, value_name = "IN.safetensors")]
        input: PathBuf,
        #[arg(long, value_name = "OUT.safetensors")]
        out: PathBuf,
    },
    /// Copy a checkpoint for deployment: only the tensors the model needs, its metadata (model,
    /// names, imgsz), optionally in half precision (half the size).
    Export {
        /// Model of the weights (default: the weights' metadata).
        #[arg(long, value_name = "NAME|FILE.yaml")]
        model: Option<String>,
        #[arg(long, value_name = "W.safetensors")]
        weights: PathBuf,
        #[arg(long, value_name = "OUT.safetensors")]
        out: PathBuf,
        /// Store f16 instead of f32.
        #[arg(long)]
        half: bool,
    },
    /// Parameters and GFLOPs as yolov5's model_info reports them.
    Info {
        /// A shipped model (yolov5s, ghost, ghost-coord, ghost-carafe, ghost-coord-carafe,
        /// ghost-se, ghost-coord-se, gy) or a YOLOv5 model YAML file.
        #[arg(long, value_name = "NAME|FILE.yaml")]
        model: String,
        /// Number of classes (overrides the YAML's nc).
        #[arg(long)]
        nc: Option<usize>,
        /// Print {"params", "params_fused", "gflops", "weight_mb", ...} as JSON.
        #[arg(long)]
        json: bool,
        /// With --json, add the resolved layers (inputs, module, channels) under "architecture".
        #[arg(long)]
        layers: bool,
    },
}

#[derive(Debug, Subcommand)]
pub enum OrbCommand {
    /// Extract ORB features from an image (ORB-SLAM's extractor).
    Extract(OrbExtractArgs),
}

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Time ORB extraction over every image of a folder.
    Orb(BenchOrbArgs),
    /// Time the dense mapping thread per keyframe (back-projection, SOR, voxel grid, octree
    /// insertion) on a sequence with ground truth; optionally write the clouds and scans for
    /// PCL's and OctoMap's tools.
    Dense(BenchDenseArgs),
    /// The paper's comparison tables (7, 8, 9, 12) on a suite of sequences: every sequence run
    /// N times in each mode (none, box, box-depth, box-still), ATE and RPE as evo computes them.
    Slam(BenchSlamArgs),
    /// Time one training step of a detector (forward, loss, backward; random weights) and each
    /// kind of operation in it.
    Train(BenchTrainArgs),
    /// Time one forward pass of a detector (random weights) on a WxH input.
    Detect {
        #[arg(long, value_name = "NAME|FILE.yaml", default_value = "gy")]
        model: String,
        #[arg(long)]
        nc: Option<usize>,
        /// Input size WIDTHxHEIGHT (multiples of 32).
        #[arg(long, default_value = "640x640")]
        imgsz: String,
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Timed runs after two warm-up runs.
        #[arg(long, default_value_t = 10)]
        runs: usize,
        /// Arithmetic of the convolutions' products.
        #[arg(long, value_enum, default_value = "fp32")]
        precision: Precision,
        /// Also time every layer (median ms per layer over the runs; JSON key `layers`).
        #[arg(long)]
        layers: bool,
        /// Trained weights (safetensors) instead of random ones: a trained network's
        /// activations can cost differently (e.g. values near the float range's bottom).
        #[arg(long, value_name = "FILE.safetensors")]
        weights: Option<PathBuf>,
        /// Time on this image instead of a synthetic pattern, letterboxed as `gyslam detect`
        /// does to the longest side of --imgsz (a 640x480 frame at 320x320 becomes 320x256).
        #[arg(long, value_name = "FILE")]
        image: Option<PathBuf>,
        /// Print {"ms_median", "ms_p90"} as JSON.
        #[arg(long)]
        json: bool,
    },
}

/// Arithmetic of the detector's convolution products.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Precision {
    /// Exact single precision (PyTorch's results to ~1e-5).
    Fp32,
    /// bf16 products with fp32 sums on AMX tiles (Sapphire Rapids and later Xeons): several
    /// times faster, ~0.4% error per product; an error on CPUs without AMX.
    Bf16,
}

#[derive(Debug, Args)]
pub struct BenchSlamArgs {
    /// A folder of sequences (as `gyslam sim suite` writes), or one sequence folder; each
    /// needs groundtruth.txt.
    #[arg(long, value_name = "DIR")]
    pub suite: PathBuf,
    /// Runs per sequence and mode (the paper: 10).
    #[arg(long, default_value_t = 10, value_name = "N")]
    pub runs: usize,
    /// Comma-separated: none (plain RGB-D SLAM), box (GY-SLAM's filter), box-depth, box-still.
    #[arg(long, default_value = "none,box,box-depth")]
    pub modes: String,
    /// Report folder: report.md, table7_ate.csv, table8_rpe_trans.csv, table9_rpe_rot.csv,
    /// table12_timing.csv, moving_inliers.csv (simulator suites), runs.csv, plots/, runs/.
    #[arg(long, value_name = "REPORT_DIR")]
    pub out: PathBuf,
    /// Where the box modes get their boxes (as `gyslam run --detector`).
    #[arg(long, default_value = "labels")]
    pub detector: String,
    /// Only these sequences (comma-separated folder names).
    #[arg(long)]
    pub sequences: Option<String>,
    /// Stop each run after this many frames.
    #[arg(long)]
    pub max_frames: Option<usize>,
    /// Run each sequence in one thread (bit-reproducible; the runs of a cell are then equal).
    #[arg(long)]
    pub sequential: bool,
}

#[derive(Debug, Args)]
pub struct BenchDenseArgs {
    /// Sequence folder (TUM layout) with groundtruth.txt.
    #[arg(long, value_name = "DIR")]
    pub sequence: PathBuf,
    /// Settings file or preset (default as `gyslam run`).
    #[arg(long, value_name = "FILE")]
    pub settings: Option<String>,
    /// Every N-th frame is a keyframe.
    #[arg(long, default_value_t = 15, value_name = "N")]
    pub every: usize,
    #[arg(long, default_value_t = 20, value_name = "K")]
    pub max_keyframes: usize,
    /// Voxel leaf of the local clouds (m).
    #[arg(long, default_value_t = 0.02, value_name = "M")]
    pub leaf: f32,
    #[arg(long, default_value_t = 0.05, value_name = "M")]
    pub octree_res: f64,
    /// Timed octree builds (all scans into a fresh tree).
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// Write raw_KKK.pcd (each keyframe's back-projection, camera frame) and scans.txt (the
    /// octree scans, world frame, OctoMap reference format) here.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Extractor settings shared by `orb extract` and `bench orb`.
#[derive(Debug, Args)]
pub struct OrbSettingsArgs {
    /// Number of features (overrides the settings file's ORBextractor.nFeatures).
    #[arg(long, value_name = "N")]
    pub features: Option<u32>,
    /// ORB-SLAM2/3 settings file (or preset TUM1/TUM2/TUM3) giving ORBextractor.*.
    #[arg(long, value_name = "FILE")]
    pub settings: Option<String>,
    /// Threads to spread the pyramid levels over (1 = the calling thread only).
    #[arg(long, value_name = "T", default_value_t = 1)]
    pub threads: usize,
    /// ORB-SLAM's selection exactly (FAST score, every corner to the quadtree) instead of the
    /// more repeatable default (Harris-ranked pool of the best corners to the quadtree).
    #[arg(long)]
    pub exact_orb_slam: bool,
    /// Size of the Harris-ranked pool the quadtree chooses from, as a multiple of each level's
    /// budget (default 1.0; ignored with --exact-orb-slam).
    #[arg(long, value_name = "F")]
    pub pool: Option<f32>,
}

#[derive(Debug, Args)]
pub struct OrbExtractArgs {
    /// Image file (PNG, JPEG, ...); colour is converted to grey.
    #[arg(value_name = "IMAGE")]
    pub image: PathBuf,
    #[command(flatten)]
    pub orb: OrbSettingsArgs,
    /// Grey or binary PNG of the image's size: no feature where it is non-zero.
    #[arg(long, value_name = "MASK.png")]
    pub mask: Option<PathBuf>,
    /// Print {"keypoints": [...], "descriptors": [...]} as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write the image with the keypoints drawn (circle = patch size, radius = orientation).
    #[arg(long, value_name = "OUT.png")]
    pub draw: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct BenchOrbArgs {
    /// Folder of images (every PNG/JPEG in it, sorted by name).
    #[arg(long, value_name = "DIR")]
    pub images: PathBuf,
    #[command(flatten)]
    pub orb: OrbSettingsArgs,
    /// Print {"ms_per_frame_median", "ms_per_frame_p90", "features_mean", ...} as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Sequence folder in TUM RGB-D layout (rgb.txt, depth.txt, rgb/, depth/).
    #[arg(long, value_name = "DIR")]
    pub sequence: PathBuf,
    /// ORB-SLAM2/3 settings file or preset (TUM1, TUM2, TUM3); default: DIR/settings.yaml, else
    /// the preset named by a freiburg1/2/3 folder name.
    #[arg(long, value_name = "FILE")]
    pub settings: Option<String>,
    /// Output folder: trajectory.txt, keyframes.txt, stats.json, and map/ (cloud.pcd, cloud.ply,
    /// octree.bt, grid.pgm, grid.yaml, grid.png, cloud_top.png) unless --no-dense.
    #[arg(long, value_name = "OUT")]
    pub out: PathBuf,
    /// Dynamic-object boxes: `none` (plain ORB-SLAM3-style RGB-D SLAM), `labels` (precomputed
    /// detections in DIR/labels/<rgb stem>.txt, YOLO format with optional confidence), or
    /// `gy[:WEIGHTS.safetensors]` (the GY network, nc 3, YOLOv5-named weights, by default the
    /// shipped models/gy-sim.safetensors, run on every frame in its own thread at the settings'
    /// Detector.ImageSize, else at the size the weights were trained at; `MODEL:WEIGHTS` for
    /// another shipped model or a model YAML). Boxes of the settings' Detector.DynamicClasses
    /// (default person, robot) are dynamic.
    #[arg(long, default_value = "none")]
    pub detector: String,
    /// Turn the dense mapping thread off.
    #[arg(long)]
    pub no_dense: bool,
    /// Run every stage in one thread, in order: bit-reproducible.
    #[arg(long)]
    pub sequential: bool,
    /// Show a live viewer (not available in this build: a warning, then the run goes on).
    #[arg(long)]
    pub viewer: bool,
    /// Stop after this many frames.
    #[arg(long)]
    pub max_frames: Option<usize>,
    /// Skip local bundle adjustment after each keyframe (tracking, triangulation and fusion
    /// only).
    #[arg(long)]
    pub no_local_ba: bool,
    /// With a detector: drop every feature in a dynamic box (`box`, GY-SLAM's method), only
    /// those on the object, keeping the background behind it, with the motion check
    /// (`box-depth`, the default: with the shipped GY model its median ATE is at or below
    /// `box`'s on nine or ten of the ten simulator suite sequences in 3-run benchmarks, and it
    /// catches the people the detector misses, see docs/BENCHMARKS.md), or every feature in boxes
    /// whose content moves, keeping still ones (`box-still`).
    #[arg(long, value_enum, default_value = "box-depth")]
    pub dynamic_filter: crate::commands::run_detections::DynamicFilter,
    /// The geometric motion check (also without a detector): a keypoint that lies clearly in
    /// front of what the depth image 20 tracked frames earlier saw at its place is on something
    /// that moved there; it is left out of the pose and the map. On with `box-depth`, where it also
    /// keeps, of the features inside boxes, only those whose depth agrees with that frame's.
    #[arg(long)]
    pub motion_check: bool,
    #[command(flatten)]
    pub dense: DenseArgs,
}

/// The dense mapping thread's settings (outputs in OUT/map/).
#[derive(Debug, Clone, Args)]
pub struct DenseArgs {
    /// Back-project every N-th pixel of a keyframe in each direction.
    #[arg(long, default_value_t = 4, value_name = "N")]
    pub dense_stride: usize,
    /// Depth readings beyond this are dropped (m); default: the settings' close/far threshold
    /// (ThDepth x baseline), where depth is still reliable.
    #[arg(long, value_name = "M")]
    pub dense_max_depth: Option<f32>,
    /// Pixels of dynamic boxes: drop the whole box (`box`, GY-SLAM's method) or only the
    /// object and each box's bottom quarter (legs), keeping background clearly behind the
    /// object (`box-depth`; measured to leave a few ghosts, 94-100% of points within 5 cm
    /// against 100% for whole boxes, see docs/BENCHMARKS.md).
    #[arg(long, value_enum, default_value = "box")]
    pub dense_masking: DenseMasking,
    /// Voxel leaf of the cloud (m).
    #[arg(long, default_value_t = 0.02, value_name = "M")]
    pub dense_leaf: f32,
    /// Octree resolution (m); also the grid's cell size.
    #[arg(long, default_value_t = 0.05, value_name = "M")]
    pub octree_res: f64,
    /// Lowest obstacle height above the floor (m): the robot's clearance.
    #[arg(long, default_value_t = 0.1, value_name = "M")]
    pub grid_min_height: f64,
    /// Highest obstacle height above the floor (m): the robot's working height plus 0.1 m.
    #[arg(long, default_value_t = 1.1, value_name = "M")]
    pub grid_max_height: f64,
    /// Obstacles in the grid are grown by this radius (m).
    #[arg(long, default_value_t = 0.15, value_name = "M")]
    pub robot_radius: f64,
    /// The camera's height above the floor (m), for a camera fixed on a robot; default: the
    /// floor plane is fitted to the cloud.
    #[arg(long, value_name = "M")]
    pub camera_height: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DenseMasking {
    Box,
    BoxDepth,
}

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Folder for the demo's outputs: the sequence, the run, plots.
    #[arg(long, default_value = "demo_out")]
    pub out: PathBuf,
    /// Frames of the simulated sequence.
    #[arg(long, default_value_t = 300)]
    pub frames: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TrainDevice {
    Cpu,
    Cuda,
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Dataset description (YOLO data.yaml: path, train, val, nc, names).
    #[arg(long, value_name = "DATA.yaml")]
    pub data: PathBuf,
    /// A shipped model name or a YOLOv5 model YAML file (nc is taken from the data).
    #[arg(long, value_name = "NAME|CFG.yaml", default_value = "gy")]
    pub model: String,
    /// Initial weights (safetensors, PyTorch names): the tensors whose names and shapes fit are
    /// copied (as train.py does); random initialisation without.
    #[arg(long, value_name = "INIT.safetensors")]
    pub weights: Option<PathBuf>,
    /// A yolov5 hyperparameter file (default: hyp.scratch-low's values).
    #[arg(long, value_name = "HYP.yaml")]
    pub hyp: Option<PathBuf>,
    #[arg(long, default_value_t = 300)]
    pub epochs: usize,
    #[arg(long, default_value_t = 16)]
    pub batch: usize,
    /// Training image size (square, a multiple of 32).
    #[arg(long, default_value_t = 640)]
    pub imgsz: usize,
    /// `cuda`: dense convolutions as cuBLAS products on GPU 0, the rest on the CPU (a build
    /// with `--features cuda`, and an NVIDIA driver at run time).
    #[arg(long, value_enum, default_value_t = TrainDevice::Cpu)]
    pub device: TrainDevice,
    /// Threads for augmentation and the network (default: all cores).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Output folder: results.csv, results.png, last/best.safetensors, last_state.safetensors.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Continue the interrupted run in --out exactly where its last epoch ended.
    #[arg(long)]
    pub resume: bool,
    /// Seed of the initialisation, the shuffling and the augmentation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Keep the model's anchors as they are. By default (yolov5's AutoAnchor) a fresh run
    /// checks their fit to the training boxes and, below 0.98 best possible recall, evolves
    /// new ones (k-means + genetic refinement) and keeps them if they recall more; they are
    /// saved in the checkpoints' `model.N.anchors`, which inference uses.
    #[arg(long)]
    pub noautoanchor: bool,
    /// The weight EMA's decay D: after n optimizer steps the checkpoints' weights are averaged
    /// with decay D * (1 - exp(-n / TAU)). yolov5's 0.9999 and 2000 are made for runs of 10^5
    /// steps; a fine-tune of a few hundred steps (an epoch of 3600 images at batch 16 is 56
    /// steps) wants e.g. 0.99 and 50, else its "EMA" is the last step's raw weights.
    #[arg(long, default_value_t = gy_detect::train::optim::EmaHyp::YOLOV5.decay, value_name = "D")]
    pub ema_decay: f64,
    /// The EMA's warm-up in optimizer steps (TAU above).
    #[arg(long, default_value_t = gy_detect::train::optim::EmaHyp::YOLOV5.tau, value_name = "TAU")]
    pub ema_tau: f64,
    /// Stop after this many epochs as if interrupted (tests of --resume).
    #[arg(long, hide = true)]
    pub stop_after: Option<usize>,
}

#[derive(Debug, Args)]
pub struct ValArgs {
    /// Dataset description (YOLO data.yaml); its val split is scored.
    #[arg(long, value_name = "DATA.yaml")]
    pub data: PathBuf,
    /// A shipped model name or a YOLOv5 model YAML file (default: the weights' metadata, else gy).
    #[arg(long, value_name = "NAME|CFG.yaml")]
    pub model: Option<String>,
    /// Weights (default: the shipped models/gy-sim.safetensors).
    #[arg(long, value_name = "W.safetensors")]
    pub weights: Option<PathBuf>,
    /// Inference size (default: the weights' training size, else 640).
    #[arg(long)]
    pub imgsz: Option<usize>,
    #[arg(long, default_value_t = 0.001)]
    pub conf: f32,
    #[arg(long, default_value_t = 0.6)]
    pub iou: f32,
    /// Arithmetic of the convolutions' products.
    #[arg(long, value_enum, default_value = "fp32")]
    pub precision: Precision,
    /// Print {"map50","map","per_class":[...]} as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct BenchTrainArgs {
    #[arg(long, value_name = "NAME|FILE.yaml", default_value = "gy")]
    pub model: String,
    #[arg(long, default_value_t = 3)]
    pub nc: usize,
    /// Square training size (a multiple of 32).
    #[arg(long, default_value_t = 320)]
    pub imgsz: usize,
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Timed steps after one warm-up step.
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// `cuda`: the dense convolutions on the GPU (as `gyslam train --device cuda`); the run
    /// then also computes one step's gradients on the CPU and reports how far apart they are.
    #[arg(long, value_enum, default_value_t = TrainDevice::Cpu)]
    pub device: TrainDevice,
    /// Print {"ms_forward","ms_backward","ms_step","images_per_s","ops":{...}} as JSON.
    #[arg(long)]
    pub json: bool,
}

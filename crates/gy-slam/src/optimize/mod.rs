//! Optimisation: motion-only bundle adjustment of one pose (tracking), bundle adjustment of
//! keyframes and points (local mapping), and the shared pieces of
//! the reprojection model (residuals, Jacobians, robust weights).

mod bundle;
mod pose;
mod reprojection;

pub use bundle::{BaCamera, BaObservation, BaProblem, BundleAdjuster};
pub use pose::{optimize_pose, PoseObservation, PoseResult};
pub use reprojection::{chi2_threshold, huber_cost, huber_weight, CHI2_MONO, CHI2_STEREO};

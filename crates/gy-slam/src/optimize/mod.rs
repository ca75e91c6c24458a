//! Optimisation: motion-only bundle adjustment of one pose (tracking), and the shared pieces of
//! the reprojection model (residuals, Jacobians, robust weights).

mod pose;
mod reprojection;

pub use pose::{optimize_pose, PoseObservation, PoseResult};
pub use reprojection::{huber_weight, CHI2_MONO, CHI2_STEREO};

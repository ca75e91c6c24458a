//! Trajectory evaluation with evo's semantics (evo 1.38: `evo_ape`, `evo_rpe`).
//!
//! The pipeline is evo's: associate the two trajectories by nearest timestamp ([`sync`]), align
//! the estimate to the reference ([`align`]), compute per-pose errors for a [`PoseRelation`]
//! ([`metrics`]), summarise them ([`Statistics`]). Results agree with evo to ~1e-12 relative on
//! the reference fixtures (see the crate's tests and docs/BENCHMARKS.md).

pub mod align;
pub mod metrics;
pub mod plot;
pub mod report;
pub mod stats;
pub mod sync;

pub use align::Alignment;
pub use metrics::{ape, rpe, ApeOptions, DeltaUnit, EvalResult, Metric, PoseRelation, RpeOptions};
pub use stats::Statistics;
pub use sync::{associate_trajectories, SyncOptions};

use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum EvalError {
    #[error("found no matching timestamps between reference and estimate with max. time diff {max_diff} (s) and time offset {offset} (s)")]
    NoMatches { max_diff: f64, offset: f64 },
    #[error("alignment failed")]
    Alignment(#[from] gy_geom::GeometryError),
    #[error("delta = {delta} ({unit}) produced an empty index list - try lower values")]
    NoPairs { delta: f64, unit: &'static str },
    #[error("invalid option: {0}")]
    InvalidOption(String),
}

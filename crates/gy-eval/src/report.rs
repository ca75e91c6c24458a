//! Text and JSON reports of an evaluation, laid out like evo's console output.

use crate::metrics::EvalResult;
use serde::Serialize;
use std::fmt::Write as _;

/// The JSON object of `gyslam eval ape|rpe --json`.
#[derive(Debug, Serialize)]
pub struct JsonReport {
    /// rmse, mean, median, std, min, max, sse.
    #[serde(flatten)]
    pub stats: crate::Statistics,
    /// APE: poses associated; RPE: pose pairs compared.
    pub pairs: usize,
    pub metric: &'static str,
    pub relation: &'static str,
    pub unit: &'static str,
    pub alignment: &'static str,
    /// The scale the alignment applied (1 without scale correction).
    pub scale: f64,
}

impl JsonReport {
    pub fn new(r: &EvalResult) -> Self {
        JsonReport {
            stats: r.stats,
            pairs: r.pairs(),
            metric: match r.metric {
                crate::Metric::Ape => "ape",
                crate::Metric::Rpe => "rpe",
            },
            relation: match r.relation {
                crate::PoseRelation::TranslationPart => "trans",
                crate::PoseRelation::RotationAngleDeg => "angle_deg",
                crate::PoseRelation::RotationAngleRad => "angle_rad",
            },
            unit: r.relation.unit(),
            alignment: match r.alignment {
                crate::Alignment::None => "none",
                crate::Alignment::Se3 => "se3",
                crate::Alignment::Sim3 => "sim3",
                crate::Alignment::ScaleOnly => "scale",
                crate::Alignment::Origin => "origin",
            },
            scale: r.transform.scale,
        }
    }
}

/// evo's result table: the title, the alignment, then the statistics in alphabetical order.
pub fn text_table(r: &EvalResult) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "{}", r.title());
    if let Some(d) = &r.delta_description {
        let _ = writeln!(out, "for {d}");
    }
    let _ = writeln!(out, "{}", r.alignment.description());
    if matches!(r.alignment, crate::Alignment::Sim3 | crate::Alignment::ScaleOnly) {
        let _ = writeln!(out, "scale correction: {:.6}", r.transform.scale);
    }
    let _ = writeln!(out);
    let s = &r.stats;
    for (name, v) in [
        ("max", s.max),
        ("mean", s.mean),
        ("median", s.median),
        ("min", s.min),
        ("rmse", s.rmse),
        ("sse", s.sse),
        ("std", s.std),
    ] {
        let _ = writeln!(out, "{name:>10}\t{v:.6}");
    }
    let what = if r.id_pairs.is_empty() { "poses" } else { "pose pairs" };
    let _ = writeln!(out, "{:>10}\t{} {what}", "pairs", r.pairs());
    out
}

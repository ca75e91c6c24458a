//! yolov5 hyperparameter files (`hyp.scratch-low.yaml` and the like): the keys this trainer
//! implements are read; augmentations it does not implement must be 0 in the file (an error
//! names the key otherwise), so a run never silently differs from the file it was given.

use super::augment::Hyp;
use super::optim::OptimHyp;
use crate::loss::LossGains;
use std::path::Path;
use yaml_rust2::{Yaml, YamlLoader};

/// Everything a hyp file sets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HypFile {
    pub optim: OptimHyp,
    pub augment: Hyp,
    pub loss: LossGains,
}

impl Default for HypFile {
    /// hyp.scratch-low.yaml (yolov5 v7.0's default).
    fn default() -> Self {
        HypFile {
            optim: OptimHyp::scratch_low(),
            augment: Hyp::scratch_low(),
            loss: LossGains::default(),
        }
    }
}

/// Keys yolov5 files carry that this trainer has no use for.
const IGNORED: [&str; 2] = ["iou_t", "anchors"];
/// Augmentations (and loss options) not implemented: allowed only at their neutral value.
const NEUTRAL: [(&str, f64); 8] = [
    ("degrees", 0.0),
    ("shear", 0.0),
    ("perspective", 0.0),
    ("flipud", 0.0),
    ("mixup", 0.0),
    ("copy_paste", 0.0),
    ("fl_gamma", 0.0),
    ("cls_pw", 1.0),
];

pub fn parse_hyp(path: &Path, text: &str) -> Result<HypFile, String> {
    let bad = |m: String| format!("{}: {m}", path.display());
    let docs = YamlLoader::load_from_str(text).map_err(|e| bad(format!("not YAML: {e}")))?;
    let Some(Yaml::Hash(map)) = docs.into_iter().next() else {
        return Err(bad("expected `key: value` lines".into()));
    };
    let mut h = HypFile::default();
    for (k, v) in &map {
        let key = k.as_str().ok_or_else(|| bad(format!("key {k:?} is not text")))?;
        if IGNORED.contains(&key) {
            continue;
        }
        let value = match v {
            Yaml::Real(r) => r
                .parse::<f64>()
                .map_err(|_| bad(format!("`{key}`: `{r}` is not a number")))?,
            Yaml::Integer(i) => *i as f64,
            other => return Err(bad(format!("`{key}` must be a number, found {other:?}"))),
        };
        if !value.is_finite() || value < 0.0 {
            return Err(bad(format!("`{key}` must be a finite number >= 0, found {value}")));
        }
        let (o, a, l) = (&mut h.optim, &mut h.augment, &mut h.loss);
        match key {
            "lr0" => o.lr0 = value,
            "lrf" => o.lrf = value,
            // Momentum 1 or more never forgets a gradient: SGD diverges.
            "momentum" if value < 1.0 => o.momentum = value,
            "weight_decay" => o.weight_decay = value,
            "warmup_epochs" => o.warmup_epochs = value,
            "warmup_momentum" if value < 1.0 => o.warmup_momentum = value,
            "momentum" | "warmup_momentum" => {
                return Err(bad(format!("`{key}` must be below 1, found {value}")));
            }
            "warmup_bias_lr" => o.warmup_bias_lr = value,
            "box" => l.box_gain = value,
            "cls" => l.cls_gain = value,
            "obj" => l.obj_gain = value,
            "obj_pw" if value == 1.0 => {}
            "anchor_t" if value > 1.0 => l.anchor_t = value,
            "anchor_t" => return Err(bad(format!("`anchor_t` must be above 1, found {value}"))),
            "hsv_h" => a.hsv_h = value as f32,
            "hsv_s" => a.hsv_s = value as f32,
            "hsv_v" => a.hsv_v = value as f32,
            "translate" if value < 0.5 => a.translate = value as f32,
            "scale" if value < 1.0 => a.scale = value as f32,
            "fliplr" if value <= 1.0 => a.fliplr = value as f32,
            "mosaic" if value <= 1.0 => a.mosaic = value as f32,
            "translate" | "scale" | "fliplr" | "mosaic" => {
                return Err(bad(format!("`{key}` {value} is out of range")));
            }
            _ => match NEUTRAL.iter().find(|(n, _)| *n == key) {
                Some(&(_, neutral)) if value == neutral => {}
                Some(&(_, neutral)) => {
                    return Err(bad(format!(
                        "`{key}: {value}` is not supported by this trainer (only {neutral})"
                    )))
                }
                None if key == "obj_pw" => {
                    return Err(bad(format!(
                        "`obj_pw: {value}` is not supported by this trainer (only 1.0)"
                    )))
                }
                None => return Err(bad(format!("unknown hyperparameter `{key}`"))),
            },
        }
    }
    Ok(h)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// yolov5 v7.0's data/hyps/hyp.scratch-low.yaml, values as published.
    const SCRATCH_LOW: &str = "lr0: 0.01\nlrf: 0.01\nmomentum: 0.937\nweight_decay: 0.0005\nwarmup_epochs: 3.0\nwarmup_momentum: 0.8\nwarmup_bias_lr: 0.1\nbox: 0.05\ncls: 0.5\ncls_pw: 1.0\nobj: 1.0\nobj_pw: 1.0\niou_t: 0.20\nanchor_t: 4.0\nfl_gamma: 0.0\nhsv_h: 0.015\nhsv_s: 0.7\nhsv_v: 0.4\ndegrees: 0.0\ntranslate: 0.1\nscale: 0.5\nshear: 0.0\nperspective: 0.0\nflipud: 0.0\nfliplr: 0.5\nmosaic: 1.0\nmixup: 0.0\ncopy_paste: 0.0\n";

    #[test]
    fn scratch_low_is_the_default_and_unsupported_keys_are_named() {
        let p = Path::new("hyp.yaml");
        assert_eq!(parse_hyp(p, SCRATCH_LOW).unwrap(), HypFile::default());
        let changed = parse_hyp(p, "lr0: 0.02\nmosaic: 0.5\nbox: 0.1\n").unwrap();
        assert_eq!(
            (changed.optim.lr0, changed.augment.mosaic, changed.loss.box_gain),
            (0.02, 0.5, 0.1)
        );
        for (text, needle) in [
            ("mixup: 0.1\n", "`mixup: 0.1` is not supported"),
            ("degrees: 5\n", "`degrees: 5` is not supported"),
            ("lr0: x\n", "must be a number"),
            ("warp: 1\n", "unknown hyperparameter `warp`"),
            ("scale: 1.5\n", "out of range"),
            ("momentum: 1.5\n", "`momentum` must be below 1"),
            ("warmup_momentum: 1\n", "`warmup_momentum` must be below 1"),
        ] {
            let e = parse_hyp(p, text).unwrap_err();
            assert!(e.contains(needle) && e.starts_with("hyp.yaml"), "{text}: {e}");
        }
    }
}

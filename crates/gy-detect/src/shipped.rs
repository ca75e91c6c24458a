//! The shipped default model, `models/gy-sim.safetensors`: GY (nc 3: person, robot, package)
//! trained with `gyslam train` on the simulator's detection dataset (models/README.md says how).
//! It is embedded in the binary so `--detector gy`, `gyslam detect` and `gyslam val` work from
//! any directory; its metadata names the model, the classes and the training image size, which
//! those commands take as their defaults.

use crate::arch::Architecture;
use crate::config::ModelConfig;
use crate::nn::{Network, Weights};

/// The file the bytes come from, for messages.
pub const SHIPPED_MODEL_PATH: &str = "models/gy-sim.safetensors";

#[cfg(shipped_model)]
static BYTES: Option<&[u8]> = Some(include_bytes!("../../../models/gy-sim.safetensors"));
#[cfg(not(shipped_model))]
static BYTES: Option<&[u8]> = None;

/// Whether this build embeds the shipped model (the checkout had models/gy-sim.safetensors).
pub fn available() -> bool {
    BYTES.is_some()
}

/// The shipped weights with their metadata (`model`, `names`, `imgsz`, `nc`).
pub fn shipped_weights() -> Result<Weights, String> {
    let bytes =
        BYTES.ok_or_else(|| format!("no shipped model: {SHIPPED_MODEL_PATH} was absent when this binary was built"))?;
    Weights::from_bytes(bytes).map_err(|e| format!("{SHIPPED_MODEL_PATH}: {e}"))
}

/// The shipped model ready for inference, its training image size and class names.
pub struct ShippedModel {
    pub net: Network,
    pub imgsz: usize,
    pub names: Vec<String>,
}

pub fn shipped_model() -> Result<ShippedModel, String> {
    let w = shipped_weights()?;
    let meta = |k: &str| w.metadata.get(k).cloned().unwrap_or_default();
    let model = meta("model");
    let nc = meta("nc").parse().ok();
    let bad = |e: String| format!("{SHIPPED_MODEL_PATH}: {e}");
    let cfg = ModelConfig::load(&model).map_err(|e| bad(e.to_string()))?;
    let arch = Architecture::from_config(&cfg, nc).map_err(|e| bad(e.to_string()))?;
    let net = Network::new(arch, &w).map_err(|e| bad(e.to_string()))?;
    Ok(ShippedModel {
        net,
        imgsz: meta("imgsz").parse().unwrap_or(320),
        names: meta("names").split(',').map(str::to_string).collect(),
    })
}

//! `gyslam detect info`.

use crate::cli::DetectCommand;
use crate::exit::BadInput;
use anyhow::Result;
use gy_detect::{complexity, Architecture, ModelConfig};
use serde::Serialize;

pub fn run(command: DetectCommand) -> Result<()> {
    match command {
        DetectCommand::Info { model, nc, json } => info(&model, nc, json),
    }
}

#[derive(Serialize)]
struct Info {
    model: String,
    nc: usize,
    layers: usize,
    params: u64,
    params_fused: u64,
    gflops: f64,
    weight_mb: f64,
}

fn info(model: &str, nc: Option<usize>, json: bool) -> Result<()> {
    if nc == Some(0) {
        return Err(BadInput("--nc must be at least 1".into()).into());
    }
    let cfg = ModelConfig::load(model).map_err(|e| BadInput(e.to_string()))?;
    let arch = Architecture::from_config(&cfg, nc).map_err(|e| BadInput(e.to_string()))?;
    let c = complexity(&arch);
    let info = Info {
        model: model.to_string(),
        nc: arch.nc,
        layers: arch.layers.len(),
        params: c.params,
        params_fused: c.params_fused,
        gflops: c.gflops,
        weight_mb: c.weight_mb(),
    };
    if json {
        println!("{}", serde_json::to_string(&info)?);
    } else {
        println!(
            "{}: {} layers, {} parameters ({} fused), {:.3} GFLOPs at 640x640, {:.2} MB in fp16 (nc = {})",
            info.model, info.layers, info.params, info.params_fused, info.gflops, info.weight_mb, info.nc
        );
    }
    Ok(())
}

//! `gyslam detect info`.

use crate::cli::{DetectArgs, DetectCommand};
use crate::exit::BadInput;
use anyhow::Result;
use gy_detect::{complexity, Architecture, ModelConfig};
use serde::Serialize;

pub fn run(args: DetectArgs) -> Result<()> {
    match args.command {
        Some(DetectCommand::Info {
            model,
            nc,
            json,
            layers,
        }) => info(&model, nc, json, layers),
        Some(DetectCommand::Raw {
            model,
            nc,
            weights,
            input,
            out,
        }) => raw(&model, nc, &weights, &input, &out),
        Some(DetectCommand::Export {
            model,
            weights,
            out,
            half,
        }) => export(model, &weights, &out, half),
        None => crate::commands::detect_run::run(args.run),
    }
}

/// A network with the defaults its weights carry: `weights` (default: the shipped model),
/// `model` (default: the weights' metadata, else gy), `nc` (default: the metadata, else the
/// YAML's). Returns the network and the training image size the metadata names.
pub fn network_with_defaults(
    model: Option<&str>,
    nc: Option<usize>,
    weights: Option<&std::path::Path>,
) -> Result<(gy_detect::nn::Network, Option<usize>)> {
    if nc == Some(0) {
        return Err(BadInput("--nc must be at least 1".into()).into());
    }
    let (w, source) = match weights {
        Some(p) => (
            gy_detect::nn::Weights::load(p).map_err(|e| BadInput(e.to_string()))?,
            p.display().to_string(),
        ),
        None => (
            gy_detect::shipped::shipped_weights().map_err(BadInput)?,
            gy_detect::shipped::SHIPPED_MODEL_PATH.to_string(),
        ),
    };
    let meta_model = w.metadata.get("model").cloned();
    let model = model.map(str::to_string).or(meta_model).unwrap_or_else(|| "gy".into());
    let nc = nc.or_else(|| w.metadata.get("nc").and_then(|v| v.parse().ok()));
    let imgsz = w.metadata.get("imgsz").and_then(|v| v.parse().ok());
    let cfg = ModelConfig::load(&model).map_err(|e| BadInput(e.to_string()))?;
    let arch = Architecture::from_config(&cfg, nc).map_err(|e| BadInput(e.to_string()))?;
    let net = gy_detect::nn::Network::new(arch, &w).map_err(|e| BadInput(format!("{source}: {e}")))?;
    Ok((net, imgsz))
}

/// Keep the tensors the network loads (checked by building it) plus Detect's anchors.
fn export(model: Option<String>, weights: &std::path::Path, out: &std::path::Path, half: bool) -> Result<()> {
    let w = gy_detect::nn::Weights::load(weights).map_err(|e| BadInput(e.to_string()))?;
    let model = model.or_else(|| w.metadata.get("model").cloned()).ok_or_else(|| {
        BadInput(format!(
            "{}: no `model` in the metadata; pass --model",
            weights.display()
        ))
    })?;
    let nc = w.metadata.get("nc").and_then(|v| v.parse().ok());
    let cfg = ModelConfig::load(&model).map_err(|e| BadInput(e.to_string()))?;
    let arch = Architecture::from_config(&cfg, nc).map_err(|e| BadInput(e.to_string()))?;
    gy_detect::nn::Network::new(arch, &w).map_err(|e| BadInput(format!("{}: {e}", weights.display())))?;
    let mut kept = gy_detect::nn::Weights {
        metadata: w.metadata.clone(),
        ..Default::default()
    };
    kept.metadata.insert("model".into(), model);
    for (name, t) in &w.tensors {
        let inference = name.ends_with(".weight")
            || name.ends_with(".bias")
            || name.ends_with(".running_mean")
            || name.ends_with(".running_var")
            || name.ends_with(".anchors");
        if inference {
            kept.tensors.insert(name.clone(), t.clone());
        }
    }
    kept.save_as(out, half)?;
    eprintln!(
        "{}: {} tensors{}",
        out.display(),
        kept.tensors.len(),
        if half { " (f16)" } else { "" }
    );
    Ok(())
}

fn raw(
    model: &str,
    nc: Option<usize>,
    weights: &std::path::Path,
    input: &std::path::Path,
    out: &std::path::Path,
) -> Result<()> {
    let (net, _) = network_with_defaults(Some(model), nc, Some(weights))?;
    let io = gy_detect::nn::Weights::load(input).map_err(|e| BadInput(e.to_string()))?;
    let (shape, images) = io
        .tensors
        .get("images")
        .ok_or_else(|| BadInput(format!("{}: no tensor `images`", input.display())))?;
    if shape.len() != 4 || shape[0] != 1 || shape[1] != 3 {
        return Err(BadInput(format!(
            "{}: `images` must be [1, 3, H, W], got {shape:?}",
            input.display()
        ))
        .into());
    }
    if shape[2] % 32 != 0 || shape[3] % 32 != 0 || shape[2] == 0 || shape[3] == 0 {
        return Err(BadInput(format!(
            "{}: image size {}x{} is not a multiple of 32 in each dimension",
            input.display(),
            shape[3],
            shape[2]
        ))
        .into());
    }
    let maps = net.forward(&gy_detect::nn::Tensor::from_vec(3, shape[2], shape[3], images.clone()));
    let tensors: Vec<(&str, Vec<usize>, &[f32])> = maps
        .iter()
        .zip(["p3", "p4", "p5"])
        .map(|(m, n)| (n, vec![1, m.na, m.h, m.w, m.no], m.data.as_slice()))
        .collect();
    gy_detect::nn::Weights::save(out, &tensors).map_err(|e| anyhow::anyhow!(e))?;
    Ok(())
}

#[derive(Serialize)]
struct Info {
    #[serde(skip_serializing_if = "Option::is_none")]
    architecture: Option<Architecture>,
    model: String,
    nc: usize,
    layers: usize,
    params: u64,
    params_fused: u64,
    gflops: f64,
    weight_mb: f64,
}

fn info(model: &str, nc: Option<usize>, json: bool, layers: bool) -> Result<()> {
    if nc == Some(0) {
        return Err(BadInput("--nc must be at least 1".into()).into());
    }
    let cfg = ModelConfig::load(model).map_err(|e| BadInput(e.to_string()))?;
    let arch = Architecture::from_config(&cfg, nc).map_err(|e| BadInput(e.to_string()))?;
    let c = complexity(&arch);
    let info = Info {
        architecture: layers.then(|| arch.clone()),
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

/// Switch a network to the requested arithmetic; bf16 on a CPU without AMX is bad input.
pub fn set_precision(net: &mut gy_detect::nn::Network, precision: crate::cli::Precision) -> Result<()> {
    if precision == crate::cli::Precision::Bf16 && !net.use_bf16() {
        return Err(BadInput(
            "--precision bf16 needs AMX (amx-tile and amx-bf16: Sapphire Rapids or later); this CPU or kernel has none"
                .into(),
        )
        .into());
    }
    Ok(())
}

pub fn precision_name(precision: crate::cli::Precision) -> &'static str {
    match precision {
        crate::cli::Precision::Fp32 => "fp32",
        crate::cli::Precision::Bf16 => "bf16",
    }
}

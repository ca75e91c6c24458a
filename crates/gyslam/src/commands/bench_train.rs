//! `gyslam bench train`: the time of one training step (forward, loss and gradient, backward)
//! at a batch size and image size, its images per second, and the share of each kind of
//! operation forward and backward — the measure of whether depthwise convolutions and CARAFE
//! train at a reasonable share of their forward cost. Medians over the timed steps. With
//! `--device cuda` it times the GPU path and checks its gradients against the CPU's.

use crate::cli::{BenchTrainArgs, TrainDevice};
use crate::exit::BadInput;
use anyhow::{Context, Result};
use gy_detect::loss::{LossConfig, Target};
use gy_detect::train::graph::{Id, OpTimes};
use gy_detect::train::loss_grad::loss_and_grad;
use gy_detect::train::{Batch, Graph, TrainModel};
use gy_detect::{Architecture, ModelConfig};
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::Instant;

#[derive(Serialize)]
struct OpJson {
    forward_ms: f64,
    backward_ms: f64,
}

#[derive(Serialize)]
struct BenchJson {
    model: String,
    imgsz: usize,
    batch: usize,
    threads: usize,
    /// `cpu`, or the GPU's name.
    device: String,
    /// With a GPU: the largest difference between one step's GPU and CPU gradients, relative
    /// to each parameter's largest CPU gradient.
    #[serde(skip_serializing_if = "Option::is_none")]
    gradient_difference: Option<f64>,
    ms_forward: f64,
    ms_backward: f64,
    ms_step: f64,
    images_per_s: f64,
    ops: BTreeMap<String, OpJson>,
}

/// The forward pass of a training step on `g` and the loss's gradient at the heads: the seeds
/// of the backward pass.
fn forward_and_loss(
    model: &TrainModel,
    g: &mut Graph,
    images: &Batch,
    targets: &[Target],
    anchors: &[Vec<[f64; 2]>],
    loss_cfg: &LossConfig,
) -> Vec<(Id, Batch)> {
    let heads = model.forward(g, images.clone());
    let outs: Vec<(&Batch, usize, usize)> = heads.iter().map(|h| (g.value(h.id), h.na, h.no)).collect();
    let (_, grads) = loss_and_grad(&outs, targets, anchors, loss_cfg);
    heads.iter().zip(grads).map(|(h, gr)| (h.id, gr)).collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

pub fn run(args: BenchTrainArgs) -> Result<()> {
    if args.imgsz == 0 || !args.imgsz.is_multiple_of(32) {
        return Err(BadInput(format!("--imgsz {} is not a positive multiple of 32", args.imgsz)).into());
    }
    if args.batch == 0 || args.runs == 0 || args.nc == 0 {
        return Err(BadInput("--batch, --runs and --nc must be at least 1".into()).into());
    }
    let cfg = ModelConfig::load(&args.model).map_err(|e| BadInput(e.to_string()))?;
    let arch = Architecture::from_config(&cfg, Some(args.nc)).map_err(|e| BadInput(e.to_string()))?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.unwrap_or(0))
        .build()
        .context("starting threads")?;
    let threads = pool.current_num_threads();
    let device = match args.device {
        TrainDevice::Cpu => "cpu".to_string(),
        TrainDevice::Cuda => super::train::open_cuda()?,
    };
    let mut model = TrainModel::new(arch, 1);
    let (bs, s) = (args.batch, args.imgsz);
    // Seeded noise images and two objects per image.
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut images = Batch::zeros(bs, 3, s, s);
    for v in &mut images.data {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        *v = (state >> 40) as f32 / (1u64 << 24) as f32;
    }
    let targets: Vec<Target> = (0..bs)
        .flat_map(|i| {
            [(0.3, 0.4, 0.2, 0.5), (0.7, 0.6, 0.1, 0.15)].map(|(cx, cy, w, h)| Target {
                image: i,
                class: i % args.nc,
                cx,
                cy,
                w,
                h,
            })
        })
        .collect();
    let loss_cfg = LossConfig::scratch_low(model.arch.anchors.len(), args.nc, s);
    let anchors = model.grid_anchors();
    let (mut fwd, mut bwd, mut step) = (Vec::new(), Vec::new(), Vec::new());
    let mut ops = OpTimes::default();
    pool.install(|| {
        for run in 0..=args.runs {
            let t0 = Instant::now();
            let mut g = Graph::profiled(true);
            let seeds = forward_and_loss(&model, &mut g, &images, &targets, &anchors, &loss_cfg);
            let t1 = Instant::now();
            g.backward(&mut model.params, seeds);
            let t2 = Instant::now();
            if run > 0 {
                fwd.push((t1 - t0).as_secs_f64() * 1e3);
                bwd.push((t2 - t1).as_secs_f64() * 1e3);
                step.push((t2 - t0).as_secs_f64() * 1e3);
                if let Some(t) = g.times() {
                    for (k, v) in t.forward {
                        *ops.forward.entry(k).or_default() += v * 1e3 / args.runs as f64;
                    }
                    for (k, v) in t.backward {
                        *ops.backward.entry(k).or_default() += v * 1e3 / args.runs as f64;
                    }
                }
            }
        }
    });
    let gradient_difference = (args.device == TrainDevice::Cuda).then(|| {
        let mut gradients = || {
            model.params.zero_grad();
            pool.install(|| {
                // A training step, as timed above (BatchNorm on batch statistics).
                let mut g = Graph::new(true);
                let seeds = forward_and_loss(&model, &mut g, &images, &targets, &anchors, &loss_cfg);
                g.backward(&mut model.params, seeds);
            });
            model.params.params.iter().map(|p| p.grad.clone()).collect::<Vec<_>>()
        };
        let on_gpu = gradients();
        let _ = gy_detect::device::select(gy_detect::device::Device::Cpu);
        let on_cpu = gradients();
        on_gpu
            .iter()
            .zip(&on_cpu)
            .map(|(a, b)| {
                let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-12);
                a.iter().zip(b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs())) as f64 / scale as f64
            })
            .fold(0.0, f64::max)
    });
    let ms_step = median(step);
    let mut op_json = BTreeMap::new();
    for k in ops.forward.keys().chain(ops.backward.keys()) {
        if *k == "input" {
            continue;
        }
        op_json.insert(
            k.to_string(),
            OpJson {
                forward_ms: ops.forward.get(k).copied().unwrap_or(0.0),
                backward_ms: ops.backward.get(k).copied().unwrap_or(0.0),
            },
        );
    }
    let out = BenchJson {
        model: args.model.clone(),
        imgsz: s,
        batch: bs,
        threads,
        device,
        gradient_difference,
        ms_forward: median(fwd),
        ms_backward: median(bwd),
        ms_step,
        images_per_s: bs as f64 / (ms_step / 1e3),
        ops: op_json,
    };
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "{} {}x{} batch {} on {} threads ({}): forward {:.0} ms, backward {:.0} ms, step {:.0} ms, {:.2} images/s",
            out.model, s, s, bs, threads, out.device, out.ms_forward, out.ms_backward, out.ms_step, out.images_per_s
        );
        if let Some(d) = out.gradient_difference {
            println!("gradients, GPU against CPU: largest difference {d:.2e} of a parameter's largest gradient");
        }
        println!(
            "{:>20} {:>12} {:>12} {:>9}",
            "operation", "forward ms", "backward ms", "bwd/fwd"
        );
        for (k, v) in &out.ops {
            println!(
                "{k:>20} {:>12.1} {:>12.1} {:>9.2}",
                v.forward_ms,
                v.backward_ms,
                v.backward_ms / v.forward_ms.max(1e-9)
            );
        }
    }
    Ok(())
}

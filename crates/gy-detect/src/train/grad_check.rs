//! Gradient checks: every operation's backward pass against central finite differences of its
//! forward pass (in f64 sums of f32 values), and the trainable model against the inference
//! network on the same weights.

use super::graph::{Batch, Graph, Id};
use super::model::TrainModel;
use super::params::{Group, ParamStore};
use crate::arch::Architecture;
use crate::config::ModelConfig;
use crate::nn::Network;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Seeded test values in [-1, 1).
struct Noise(ChaCha8Rng);
impl Noise {
    fn next(&mut self) -> f32 {
        self.0.gen_range(-1.0f32..1.0)
    }
    fn vec(&mut self, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| self.next() * scale).collect()
    }
    fn batch(&mut self, n: usize, c: usize, h: usize, w: usize) -> Batch {
        Batch {
            n,
            c,
            h,
            w,
            data: self.vec(n * c * h * w, 1.0),
        }
    }
}

/// Loss = sum of output x fixed random weights (so every output element gets its own gradient).
fn loss_of(g: &Graph, outs: &[Id], r: &[Vec<f32>]) -> f64 {
    outs.iter()
        .zip(r)
        .map(|(&o, w)| {
            g.value(o)
                .data
                .iter()
                .zip(w)
                .map(|(a, b)| (*a as f64) * (*b as f64))
                .sum::<f64>()
        })
        .sum()
}

/// Check d loss / d parameter for `build` (which records a graph on an input and returns the
/// outputs) at the largest-gradient coordinates of every parameter.
fn check(name: &str, mut p: ParamStore, input: Batch, build: impl Fn(&mut Graph, &ParamStore, Id) -> Vec<Id>) {
    let run = |p: &ParamStore| {
        let mut g = Graph::new(true);
        let x = g.input(input.clone());
        let outs = build(&mut g, p, x);
        (g, outs)
    };
    let (g, outs) = run(&p);
    let mut rng = Noise(ChaCha8Rng::seed_from_u64(99));
    let r: Vec<Vec<f32>> = outs.iter().map(|&o| rng.vec(g.value(o).data.len(), 1.0)).collect();
    let seeds = outs
        .iter()
        .zip(&r)
        .map(|(&o, w)| {
            let v = g.value(o);
            (
                o,
                Batch {
                    data: w.clone(),
                    ..v.clone()
                },
            )
        })
        .collect();
    p.zero_grad();
    g.backward(&mut p, seeds);
    // f32 forward passes: the finite differences carry noise of about 1e-3 of the largest
    // gradient, so the tolerance is relative to that and to the element's own size.
    let largest = p
        .params
        .iter()
        .flat_map(|q| &q.grad)
        .fold(0.0f32, |m, v| m.max(v.abs())) as f64;
    for pi in 0..p.params.len() {
        let grad = p.params[pi].grad.clone();
        let mut order: Vec<usize> = (0..grad.len()).collect();
        order.sort_by(|&a, &b| grad[b].abs().total_cmp(&grad[a].abs()));
        for &k in order.iter().take(4).chain(order.iter().rev().take(1)) {
            let h = 1e-2f32 * p.params[pi].value[k].abs().max(0.1);
            let mut plus = p.clone();
            plus.params[pi].value[k] += h;
            let mut minus = p.clone();
            minus.params[pi].value[k] -= h;
            let (gp, op) = run(&plus);
            let (gm, om) = run(&minus);
            let numeric = (loss_of(&gp, &op, &r) - loss_of(&gm, &om, &r)) / (2.0 * h as f64);
            let analytic = grad[k] as f64;
            assert!(
                (numeric - analytic).abs() <= 1e-2 * largest + 2e-2 * analytic.abs(),
                "{name}: {} [{k}]: analytic {analytic}, numeric {numeric} (largest {largest})",
                p.params[pi].name
            );
        }
    }
}

fn conv_params(
    p: &mut ParamStore,
    rng: &mut Noise,
    name: &str,
    c2: usize,
    c1g: usize,
    k: usize,
    bias: bool,
) -> (usize, Option<usize>) {
    let fan = (c1g * k * k) as f32;
    let w = p.add_param(
        format!("{name}.weight"),
        vec![c2, c1g, k, k],
        rng.vec(c2 * c1g * k * k, 1.0 / fan.sqrt()),
        Group::Weight,
    );
    let b = bias.then(|| p.add_param(format!("{name}.bias"), vec![c2], rng.vec(c2, 0.5), Group::Bias));
    (w, b)
}

#[test]
fn convolutions_dense_grouped_depthwise_strided() {
    for (k, s, pad, g, c1, c2) in [
        (3, 1, 1, 1, 3, 4),
        (3, 2, 1, 1, 4, 5),
        (1, 1, 0, 1, 4, 6),
        (5, 1, 2, 4, 4, 4),
        (3, 2, 1, 6, 6, 6),
        (3, 1, 1, 2, 4, 6),
    ] {
        let mut rng = Noise(ChaCha8Rng::seed_from_u64(7 + k as u64 * 31 + s as u64));
        let mut p = ParamStore::default();
        let (w0, _) = conv_params(&mut p, &mut rng, "pre", c1, 2, 1, false);
        let (w, b) = conv_params(&mut p, &mut rng, "conv", c2, c1 / g, k, true);
        check(
            &format!("conv k{k} s{s} g{g}"),
            p,
            rng.batch(2, 2, 7, 6),
            move |gr, p, x| {
                let y = gr.conv(p, x, w0, None, 1, 1, 0, 1);
                vec![gr.conv(p, y, w, b, k, s, pad, g)]
            },
        );
    }
}

#[test]
fn batch_norm_activations_and_elementwise() {
    let mut rng = Noise(ChaCha8Rng::seed_from_u64(3));
    let mut p = ParamStore::default();
    let (w0, b0) = conv_params(&mut p, &mut rng, "pre", 4, 3, 3, true);
    let gamma = p.add_param(
        "bn.weight".into(),
        vec![4],
        rng.vec(4, 1.0).iter().map(|v| v + 1.5).collect(),
        Group::BnWeight,
    );
    let beta = p.add_param("bn.bias".into(), vec![4], rng.vec(4, 0.5), Group::Bias);
    let rm = p.add_buffer("bn.running_mean".into(), vec![4], vec![0.0; 4]);
    let rv = p.add_buffer("bn.running_var".into(), vec![4], vec![1.0; 4]);
    let (w1, _) = conv_params(&mut p, &mut rng, "gate", 4, 4, 1, false);
    check(
        "bn/silu/relu/sigmoid/add/mul/concat/avg-pool/upsample/coords",
        p,
        rng.batch(3, 3, 6, 5),
        move |g, p, x| {
            let y = g.conv(p, x, w0, b0, 3, 1, 1, 1);
            let y = g.batch_norm(p, y, gamma, beta, (rm, rv));
            let a = g.silu(y);
            let pooled = g.global_avg_pool(a);
            let h = g.conv(p, pooled, w1, None, 1, 1, 0, 1);
            let h = g.relu(h);
            let gate = g.sigmoid(h);
            let m = g.mul_channel(a, gate);
            let sum = g.add(m, y);
            let cat = g.concat(&[sum, a]);
            let up = g.upsample(cat, 2);
            vec![g.coords(up), m]
        },
    );
}

#[test]
fn carafe_reassembly() {
    for (s, k_up) in [(2, 5), (2, 3)] {
        let mut rng = Noise(ChaCha8Rng::seed_from_u64(11));
        let mut p = ParamStore::default();
        let (w0, b0) = conv_params(&mut p, &mut rng, "pre", 3, 2, 3, true);
        let (we, be) = conv_params(&mut p, &mut rng, "enc", s * s * k_up * k_up, 3, 3, true);
        check(
            &format!("carafe s{s} k{k_up}"),
            p,
            rng.batch(2, 2, 5, 4),
            move |g, p, x| {
                let y = g.conv(p, x, w0, b0, 3, 1, 1, 1);
                let k = g.conv(p, y, we, be, 3, 1, 1, 1);
                vec![g.carafe(y, k, s, k_up)]
            },
        );
    }
}

fn arch(name: &str) -> Architecture {
    Architecture::from_config(&ModelConfig::load(name).unwrap(), Some(3)).unwrap()
}

/// The trainable model, with BatchNorm on running statistics, is the inference network: the
/// same definition under the same names.
#[test]
fn train_model_in_eval_mode_equals_the_inference_network() {
    for name in ["gy", "yolov5s"] {
        let mut model = TrainModel::new(arch(name), 5);
        let mut rng = Noise(ChaCha8Rng::seed_from_u64(21));
        for b in model.params.buffers.iter_mut() {
            if b.name.ends_with("running_mean") {
                b.value = rng.vec(b.value.len(), 0.2);
            } else if b.name.ends_with("running_var") {
                b.value = rng.vec(b.value.len(), 0.3).iter().map(|v| v + 1.0).collect();
            }
        }
        let net = Network::new(arch(name), &model.params).unwrap();
        let input = Batch {
            data: rng.vec(3 * 64 * 96, 0.5).iter().map(|v| v + 0.5).collect(),
            ..Batch::zeros(1, 3, 64, 96)
        };
        let mut g = Graph::new(false);
        let heads = model.forward(&mut g, input.clone());
        let reference = net.forward(&crate::nn::Tensor::from_vec(3, 64, 96, input.data.clone()));
        assert_eq!(heads.len(), reference.len());
        for (h, r) in heads.iter().zip(&reference) {
            let v = g.value(h.id);
            let plane = v.h * v.w;
            let max = r.data.iter().fold(0.0f32, |m, x| m.max(x.abs()));
            for a in 0..h.na {
                for o in 0..h.no {
                    for p in 0..plane {
                        let ours = v.data[(a * h.no + o) * plane + p];
                        let theirs = r.data[(a * plane + p) * h.no + o];
                        assert!(
                            (ours - theirs).abs() <= 1e-4 * max.max(1.0),
                            "{name}: {ours} vs {theirs}"
                        );
                    }
                }
            }
        }
    }
}

/// The whole GY network in training mode: the directional derivative along the gradient equals
/// the gradient's squared norm.
/// Anchors travel with the weights: evolved ones (AutoAnchor) are written to the Detect
/// buffer, and the inference network decodes with the buffer's, not the YAML's.
#[test]
fn evolved_anchors_reach_the_inference_network_through_the_weights() {
    let mut model = TrainModel::new(arch("gy"), 1);
    let yaml = arch("gy").anchors;
    assert_eq!(Network::new(arch("gy"), &model.params).unwrap().arch.anchors, yaml);
    let evolved = vec![
        vec![12.0, 9.0, 20.0, 24.0, 40.0, 18.0],
        vec![36.0, 70.0, 80.0, 40.0, 64.0, 128.0],
        vec![120.0, 96.0, 160.0, 210.0, 400.0, 300.0],
    ];
    model.set_anchors(evolved.clone());
    assert_eq!(model.arch.anchors, evolved);
    let (name, _) = model.arch.anchor_buffer_name().unwrap();
    let buffer = &model.params.buffers[model.params.buffer(&name).unwrap()].value;
    assert_eq!(buffer[..2], [1.5, 1.125], "grid units of the P3 level (stride 8)");
    assert_eq!(buffer[buffer.len() - 2..], [12.5, 9.375], "and of P5 (stride 32)");
    let net = Network::new(arch("gy"), &model.params).unwrap();
    assert_eq!(net.arch.anchors, evolved);
    // A state loaded back (resume) takes its anchors from the buffer too.
    let mut fresh = TrainModel::new(arch("gy"), 1);
    let b = fresh.params.buffer(&name).unwrap();
    fresh.params.buffers[b].value = buffer.clone();
    fresh.anchors_from_buffer();
    assert_eq!(fresh.arch.anchors, evolved);
}

#[test]
fn whole_network_gradient_is_the_directional_derivative() {
    for name in ["yolov5s", "gy"] {
        let mut model = TrainModel::new(arch(name), 9);
        let mut rng = Noise(ChaCha8Rng::seed_from_u64(5));
        let input = Batch {
            data: rng.vec(2 * 3 * 64 * 64, 0.5).iter().map(|v| v + 0.5).collect(),
            ..Batch::zeros(2, 3, 64, 64)
        };
        let run = |m: &TrainModel| {
            let mut g = Graph::new(true);
            let heads = m.forward(&mut g, input.clone());
            let ids: Vec<Id> = heads.iter().map(|h| h.id).collect();
            (g, ids)
        };
        let (g, outs) = run(&model);
        let r: Vec<Vec<f32>> = outs.iter().map(|&o| rng.vec(g.value(o).data.len(), 1.0)).collect();
        let seeds = outs
            .iter()
            .zip(&r)
            .map(|(&o, w)| {
                (
                    o,
                    Batch {
                        data: w.clone(),
                        ..g.value(o).clone()
                    },
                )
            })
            .collect();
        model.params.zero_grad();
        g.backward(&mut model.params, seeds);

        let norm2: f64 = model
            .params
            .params
            .iter()
            .flat_map(|p| &p.grad)
            .map(|v| (*v as f64).powi(2))
            .sum();
        // A small step: BatchNorm over 2 images of 2x2 maps makes the deepest layers very curved.
        let eps = 1e-5 / norm2.sqrt();
        let shifted = |sign: f64| {
            let mut m = TrainModel {
                arch: model.arch.clone(),
                params: model.params.clone(),
            };
            for p in &mut m.params.params {
                for (v, gr) in p.value.iter_mut().zip(&p.grad) {
                    *v += (sign * eps * *gr as f64) as f32;
                }
            }
            let (g, o) = run(&m);
            loss_of(&g, &o, &r)
        };
        let numeric = (shifted(1.0) - shifted(-1.0)) / (2.0 * eps);
        assert!(
            (numeric - norm2).abs() <= 0.02 * norm2,
            "{name}: directional derivative {numeric}, |g|^2 {norm2}"
        );
    }
}

/// Max-pooling has kinks where finite differences mislead; on distinct inputs and a perturbation
/// too small to reorder them, the backward pass is the exact adjoint of the forward one.
#[test]
fn max_pool_backward_is_the_adjoint() {
    let (n, c, h, w) = (2, 3, 7, 6);
    let len = n * c * h * w;
    let mut order: Vec<usize> = (0..len).collect();
    let mut rng = Noise(ChaCha8Rng::seed_from_u64(17));
    for i in (1..len).rev() {
        let j = ((rng.next() + 1.0) * 0.5 * i as f32) as usize % (i + 1);
        order.swap(i, j);
    }
    let x = Batch {
        data: order.iter().map(|&k| k as f32 * 0.01).collect(),
        ..Batch::zeros(n, c, h, w)
    };
    let v: Vec<f32> = rng.vec(len, 1e-3);
    let run = |x: Batch| {
        let mut g = Graph::new(true);
        let i = g.input(x);
        let y = g.max_pool(i, 5);
        (g, i, y)
    };
    let (g, i, y) = run(x.clone());
    let r = rng.vec(g.value(y).data.len(), 1.0);
    let mut p = ParamStore::default();
    let dx = g.backward(
        &mut p,
        vec![(
            y,
            Batch {
                data: r.clone(),
                ..g.value(y).clone()
            },
        )],
    );
    assert_eq!(dx[0].0, i);
    let moved = Batch {
        data: x.data.iter().zip(&v).map(|(a, b)| a + b).collect(),
        ..x.clone()
    };
    let (g2, _, y2) = run(moved);
    let change: f64 = g2
        .value(y2)
        .data
        .iter()
        .zip(&g.value(y).data)
        .zip(&r)
        .map(|((a, b), w)| ((a - b) * w) as f64)
        .sum();
    let predicted: f64 = dx[0].1.data.iter().zip(&v).map(|(a, b)| (a * b) as f64).sum();
    assert!(
        (change - predicted).abs() <= 1e-2 * predicted.abs(),
        "{change} vs {predicted}"
    );
}

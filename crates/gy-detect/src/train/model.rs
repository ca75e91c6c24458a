//! The trainable network: the same [`Architecture`] the inference [`Network`](crate::nn::Network)
//! is built from, with unfolded BatchNorm, its parameters under yolov5's state-dict names, and
//! a forward pass that records a [`Graph`] to back-propagate through.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::graph::{Batch, Graph, Id};
use super::params::{Group, ParamStore};
use crate::arch::{Architecture, ModuleSpec};

/// One head level's raw output on the tape: `n x (na * no) x ny x nx`.
#[derive(Debug, Clone, Copy)]
pub struct HeadOutput {
    pub id: Id,
    pub na: usize,
    pub no: usize,
}

pub struct TrainModel {
    pub arch: Architecture,
    pub params: ParamStore,
}

/// PyTorch's default initialisation (kaiming-uniform with a = sqrt(5): uniform in
/// +-1/sqrt(fan_in), for weights and biases alike) from a seeded generator.
struct Init {
    rng: ChaCha8Rng,
}

impl Init {
    fn uniform(&mut self, n: usize, bound: f32) -> Vec<f32> {
        (0..n).map(|_| self.rng.gen_range(-bound..bound)).collect()
    }
}

struct Builder<'a> {
    p: &'a mut ParamStore,
    init: Init,
}

impl Builder<'_> {
    fn conv_weight(&mut self, name: String, c2: usize, c1g: usize, k: usize) {
        let fan_in = c1g * k * k;
        let v = self.init.uniform(c2 * fan_in, 1.0 / (fan_in as f32).sqrt());
        self.p.add_param(name, vec![c2, c1g, k, k], v, Group::Weight);
    }

    /// yolov5 Conv: `prefix.conv.weight`, `prefix.bn.{weight,bias,running_mean,running_var}`.
    fn conv(&mut self, prefix: &str, c1: usize, c2: usize, k: usize, g: usize) {
        self.conv_weight(format!("{prefix}.conv.weight"), c2, c1 / g, k);
        self.p
            .add_param(format!("{prefix}.bn.weight"), vec![c2], vec![1.0; c2], Group::BnWeight);
        self.p
            .add_param(format!("{prefix}.bn.bias"), vec![c2], vec![0.0; c2], Group::Bias);
        self.p
            .add_buffer(format!("{prefix}.bn.running_mean"), vec![c2], vec![0.0; c2]);
        self.p
            .add_buffer(format!("{prefix}.bn.running_var"), vec![c2], vec![1.0; c2]);
    }

    fn conv_bias(&mut self, prefix: &str, c1: usize, c2: usize, k: usize) {
        self.conv_weight(format!("{prefix}.weight"), c2, c1, k);
        let fan_in = c1 * k * k;
        let b = self.init.uniform(c2, 1.0 / (fan_in as f32).sqrt());
        self.p.add_param(format!("{prefix}.bias"), vec![c2], b, Group::Bias);
    }

    fn ghost(&mut self, prefix: &str, c1: usize, c2: usize, k: usize, g: usize) {
        let c_ = c2 / 2;
        self.conv(&format!("{prefix}.cv1"), c1, c_, k, g);
        self.conv(&format!("{prefix}.cv2"), c_, c_, 5, c_);
    }

    fn ghost_bottleneck(&mut self, prefix: &str, c1: usize, c2: usize, k: usize, s: usize) {
        let c_ = c2 / 2;
        self.ghost(&format!("{prefix}.conv.0"), c1, c_, 1, 1);
        if s == 2 {
            self.conv(&format!("{prefix}.conv.1"), c_, c_, k, c_);
        }
        self.ghost(&format!("{prefix}.conv.2"), c_, c2, 1, 1);
        if s == 2 {
            self.conv(&format!("{prefix}.shortcut.0"), c1, c1, k, c1);
            self.conv(&format!("{prefix}.shortcut.1"), c1, c2, 1, 1);
        }
    }

    fn module(&mut self, prefix: &str, m: &ModuleSpec, strides: &[f64]) {
        match m {
            ModuleSpec::Conv { c1, c2, k, g, .. } => self.conv(prefix, *c1, *c2, *k, *g),
            ModuleSpec::Conv2d { c1, c2, k, .. } => self.conv_bias(prefix, *c1, *c2, *k),
            ModuleSpec::GhostConv { c1, c2, k, g, .. } => self.ghost(prefix, *c1, *c2, *k, *g),
            ModuleSpec::CoordConv { c1, c2, k, .. } => self.conv(&format!("{prefix}.conv"), c1 + 2, *c2, *k, 1),
            ModuleSpec::Bottleneck { c1, c2, g, e, .. } => {
                let c_ = (*c2 as f64 * e) as usize;
                self.conv(&format!("{prefix}.cv1"), *c1, c_, 1, 1);
                self.conv(&format!("{prefix}.cv2"), c_, *c2, 3, *g);
            }
            ModuleSpec::GhostBottleneck { c1, c2, k, s } => self.ghost_bottleneck(prefix, *c1, *c2, *k, *s),
            ModuleSpec::C3 { c1, c2, n, g, e, .. } | ModuleSpec::C3Ghost { c1, c2, n, g, e, .. } => {
                let c_ = (*c2 as f64 * e) as usize;
                self.conv(&format!("{prefix}.cv1"), *c1, c_, 1, 1);
                self.conv(&format!("{prefix}.cv2"), *c1, c_, 1, 1);
                self.conv(&format!("{prefix}.cv3"), 2 * c_, *c2, 1, 1);
                for j in 0..*n {
                    let p = format!("{prefix}.m.{j}");
                    if matches!(m, ModuleSpec::C3Ghost { .. }) {
                        self.ghost_bottleneck(&p, c_, c_, 3, 1);
                    } else {
                        self.conv(&format!("{p}.cv1"), c_, c_, 1, 1);
                        self.conv(&format!("{p}.cv2"), c_, c_, 3, *g);
                    }
                }
            }
            ModuleSpec::Sppf { c1, c2, .. } => {
                self.conv(&format!("{prefix}.cv1"), *c1, c1 / 2, 1, 1);
                self.conv(&format!("{prefix}.cv2"), c1 / 2 * 4, *c2, 1, 1);
            }
            ModuleSpec::Se { c, reduction } => {
                let mid = c / reduction;
                let a = self.init.uniform(mid * c, 1.0 / (*c as f32).sqrt());
                self.p
                    .add_param(format!("{prefix}.fc.0.weight"), vec![mid, *c], a, Group::Weight);
                let b = self.init.uniform(c * mid, 1.0 / (mid as f32).sqrt());
                self.p
                    .add_param(format!("{prefix}.fc.2.weight"), vec![*c, mid], b, Group::Weight);
            }
            ModuleSpec::Carafe {
                c,
                scale,
                k_up,
                k_enc,
                c_mid,
            } => {
                self.conv_bias(&format!("{prefix}.comp"), *c, *c_mid, 1);
                self.conv_bias(&format!("{prefix}.enc"), *c_mid, scale * scale * k_up * k_up, *k_enc);
            }
            ModuleSpec::Upsample { .. } | ModuleSpec::Concat => {}
            ModuleSpec::Detect { nc, na, ch } => {
                let no = nc + 5;
                for (k, &c) in ch.iter().enumerate() {
                    let name = format!("{prefix}.m.{k}");
                    self.conv_bias(&name, c, na * no, 1);
                    // yolov5's `_initialize_biases`: objectness for ~8 objects per 640 image,
                    // classes at 0.6 / (nc - 0.99).
                    let id = self.p.param(&format!("{name}.bias")).expect("just added");
                    let s = strides.get(k).copied().unwrap_or(8.0 * 2f64.powi(k as i32));
                    let bias = &mut self.p.params[id].value;
                    for a in 0..*na {
                        bias[a * no + 4] += (8.0 / (640.0 / s).powi(2)).ln() as f32;
                        for cl in 0..*nc {
                            bias[a * no + 5 + cl] += (0.6 / (*nc as f64 - 0.99)).ln() as f32;
                        }
                    }
                }
            }
            ModuleSpec::Repeat(ms) => {
                for (j, sub) in ms.iter().enumerate() {
                    self.module(&format!("{prefix}.{j}"), sub, strides);
                }
            }
        }
    }
}

/// Write `arch`'s anchors into the Detect buffer of `store` (a model's or its EMA's).
pub fn write_anchor_buffer(store: &mut ParamStore, arch: &Architecture) {
    if let Some(b) = arch.anchor_buffer_name().and_then(|(name, _)| store.buffer(&name)) {
        store.buffers[b].value = arch.anchor_buffer();
    }
}

impl TrainModel {
    /// A freshly initialised model (seeded), with Detect's anchors as a buffer in pixels.
    pub fn new(arch: Architecture, seed: u64) -> TrainModel {
        let mut params = ParamStore::default();
        let strides = arch.head_strides();
        {
            let mut b = Builder {
                p: &mut params,
                init: Init {
                    rng: ChaCha8Rng::seed_from_u64(seed),
                },
            };
            for l in &arch.layers {
                b.module(&format!("model.{}", l.index), &l.module, &strides);
            }
        }
        if let Some((name, shape)) = arch.anchor_buffer_name() {
            // yolov5 stores the anchors in grid units (pixels / stride) after `check_anchor_order`.
            params.add_buffer(name, shape, arch.anchor_buffer());
        }
        TrainModel { arch, params }
    }

    /// Anchors per level in grid units, as the loss wants them.
    pub fn grid_anchors(&self) -> Vec<Vec<[f64; 2]>> {
        self.arch.grid_anchors()
    }

    /// New anchors (pixels per level, as a YAML writes them): the architecture and the
    /// state dict's buffer both change (autoanchor).
    pub fn set_anchors(&mut self, pixels: Vec<Vec<f64>>) {
        self.arch.anchors = pixels;
        write_anchor_buffer(&mut self.params, &self.arch);
        // The loss then uses exactly the (f32) anchors a resumed run reads back.
        self.anchors_from_buffer();
    }

    /// Make the architecture's anchors those of the state dict's buffer (after loading a
    /// state: a run that autoanchor changed goes on with its own anchors).
    pub fn anchors_from_buffer(&mut self) {
        if let Some((name, _)) = self.arch.anchor_buffer_name() {
            if let Some(b) = self.params.buffer(&name) {
                let buffer = self.params.buffers[b].value.clone();
                self.arch.set_anchor_buffer(&buffer);
            }
        }
    }

    /// Record a forward pass of `images` (n x 3 x H x W, RGB in 0..1) and return the head outputs.
    pub fn forward(&self, g: &mut Graph, images: Batch) -> Vec<HeadOutput> {
        let input = g.input(images);
        let mut outputs: Vec<Id> = Vec::with_capacity(self.arch.layers.len());
        for (i, layer) in self.arch.layers.iter().enumerate() {
            let prefix = format!("model.{}", layer.index);
            let from: Vec<Id> = if i == 0 {
                vec![input]
            } else {
                layer.from.iter().map(|&f| outputs[f]).collect()
            };
            if let ModuleSpec::Detect { nc, na, .. } = &layer.module {
                return from
                    .iter()
                    .enumerate()
                    .map(|(k, &x)| HeadOutput {
                        id: self.conv_bias(g, &format!("{prefix}.m.{k}"), x, 1, 0),
                        na: *na,
                        no: nc + 5,
                    })
                    .collect();
            }
            let y = self.module(g, &prefix, &layer.module, &from);
            outputs.push(y);
        }
        Vec::new()
    }

    fn pid(&self, name: &str) -> usize {
        self.params
            .param(name)
            .unwrap_or_else(|| panic!("TrainModel built without {name}"))
    }

    fn bid(&self, name: &str) -> usize {
        self.params
            .buffer(name)
            .unwrap_or_else(|| panic!("TrainModel built without {name}"))
    }

    #[allow(clippy::too_many_arguments)]
    fn conv(&self, g: &mut Graph, prefix: &str, x: Id, k: usize, s: usize, p: usize, groups: usize, act: bool) -> Id {
        let y = g.conv(
            &self.params,
            x,
            self.pid(&format!("{prefix}.conv.weight")),
            None,
            k,
            s,
            p,
            groups,
        );
        let y = g.batch_norm(
            &self.params,
            y,
            self.pid(&format!("{prefix}.bn.weight")),
            self.pid(&format!("{prefix}.bn.bias")),
            (
                self.bid(&format!("{prefix}.bn.running_mean")),
                self.bid(&format!("{prefix}.bn.running_var")),
            ),
        );
        if act {
            g.silu(y)
        } else {
            y
        }
    }

    fn conv_bias(&self, g: &mut Graph, prefix: &str, x: Id, k: usize, p: usize) -> Id {
        let w = self.pid(&format!("{prefix}.weight"));
        let b = self.pid(&format!("{prefix}.bias"));
        g.conv(&self.params, x, w, Some(b), k, 1, p, 1)
    }

    #[allow(clippy::too_many_arguments)]
    fn ghost(&self, g: &mut Graph, prefix: &str, x: Id, k: usize, s: usize, groups: usize, act: bool) -> Id {
        let y = self.conv(g, &format!("{prefix}.cv1"), x, k, s, k / 2, groups, act);
        let c_ = g.value(y).c;
        let z = self.conv(g, &format!("{prefix}.cv2"), y, 5, 1, 2, c_, act);
        g.concat(&[y, z])
    }

    fn ghost_bottleneck(&self, g: &mut Graph, prefix: &str, x: Id, k: usize, s: usize) -> Id {
        let mut y = self.ghost(g, &format!("{prefix}.conv.0"), x, 1, 1, 1, true);
        if s == 2 {
            let c_ = g.value(y).c;
            y = self.conv(g, &format!("{prefix}.conv.1"), y, k, s, k / 2, c_, false);
        }
        let y = self.ghost(g, &format!("{prefix}.conv.2"), y, 1, 1, 1, false);
        let short = if s == 2 {
            let c1 = g.value(x).c;
            let a = self.conv(g, &format!("{prefix}.shortcut.0"), x, k, s, k / 2, c1, false);
            self.conv(g, &format!("{prefix}.shortcut.1"), a, 1, 1, 0, 1, false)
        } else {
            x
        };
        g.add(y, short)
    }

    fn module(&self, g: &mut Graph, prefix: &str, m: &ModuleSpec, inputs: &[Id]) -> Id {
        let x = inputs[0];
        match m {
            ModuleSpec::Conv {
                k,
                s,
                p,
                g: groups,
                act,
                ..
            } => self.conv(g, prefix, x, *k, *s, *p, *groups, *act),
            ModuleSpec::Conv2d { k, p, .. } => self.conv_bias(g, prefix, x, *k, *p),
            ModuleSpec::GhostConv {
                k, s, g: groups, act, ..
            } => self.ghost(g, prefix, x, *k, *s, *groups, *act),
            ModuleSpec::CoordConv { k, s, .. } => {
                let xc = g.coords(x);
                self.conv(g, &format!("{prefix}.conv"), xc, *k, *s, k / 2, 1, true)
            }
            ModuleSpec::Bottleneck {
                c1,
                c2,
                shortcut,
                g: groups,
                ..
            } => {
                let y = self.conv(g, &format!("{prefix}.cv1"), x, 1, 1, 0, 1, true);
                let y = self.conv(g, &format!("{prefix}.cv2"), y, 3, 1, 1, *groups, true);
                if *shortcut && c1 == c2 {
                    g.add(y, x)
                } else {
                    y
                }
            }
            ModuleSpec::GhostBottleneck { k, s, .. } => self.ghost_bottleneck(g, prefix, x, *k, *s),
            ModuleSpec::C3 {
                n, shortcut, g: groups, ..
            }
            | ModuleSpec::C3Ghost {
                n, shortcut, g: groups, ..
            } => {
                let mut y = self.conv(g, &format!("{prefix}.cv1"), x, 1, 1, 0, 1, true);
                for j in 0..*n {
                    let p = format!("{prefix}.m.{j}");
                    y = if matches!(m, ModuleSpec::C3Ghost { .. }) {
                        self.ghost_bottleneck(g, &p, y, 3, 1)
                    } else {
                        let c = g.value(y).c;
                        self.module(
                            g,
                            &p,
                            &ModuleSpec::Bottleneck {
                                c1: c,
                                c2: c,
                                shortcut: *shortcut,
                                g: *groups,
                                e: 1.0,
                            },
                            &[y],
                        )
                    };
                }
                let z = self.conv(g, &format!("{prefix}.cv2"), x, 1, 1, 0, 1, true);
                let cat = g.concat(&[y, z]);
                self.conv(g, &format!("{prefix}.cv3"), cat, 1, 1, 0, 1, true)
            }
            ModuleSpec::Sppf { k, .. } => {
                let a = self.conv(g, &format!("{prefix}.cv1"), x, 1, 1, 0, 1, true);
                let b = g.max_pool(a, *k);
                let c = g.max_pool(b, *k);
                let d = g.max_pool(c, *k);
                let cat = g.concat(&[a, b, c, d]);
                self.conv(g, &format!("{prefix}.cv2"), cat, 1, 1, 0, 1, true)
            }
            ModuleSpec::Se { .. } => {
                // Linear layers as 1x1 convolutions on the pooled 1x1 map.
                let pooled = g.global_avg_pool(x);
                let fc0 = self.pid(&format!("{prefix}.fc.0.weight"));
                let fc2 = self.pid(&format!("{prefix}.fc.2.weight"));
                let h = g.conv(&self.params, pooled, fc0, None, 1, 1, 0, 1);
                let h = g.relu(h);
                let gate = g.conv(&self.params, h, fc2, None, 1, 1, 0, 1);
                let gate = g.sigmoid(gate);
                g.mul_channel(x, gate)
            }
            ModuleSpec::Carafe { scale, k_up, k_enc, .. } => {
                let c = self.conv_bias(g, &format!("{prefix}.comp"), x, 1, 0);
                let kern = self.conv_bias(g, &format!("{prefix}.enc"), c, *k_enc, k_enc / 2);
                g.carafe(x, kern, *scale, *k_up)
            }
            ModuleSpec::Upsample { scale } => g.upsample(x, *scale),
            ModuleSpec::Concat => g.concat(inputs),
            ModuleSpec::Detect { .. } => unreachable!("Detect is handled in forward"),
            ModuleSpec::Repeat(ms) => {
                let mut y = x;
                for (j, sub) in ms.iter().enumerate() {
                    y = self.module(g, &format!("{prefix}.{j}"), sub, &[y]);
                }
                y
            }
        }
    }
}

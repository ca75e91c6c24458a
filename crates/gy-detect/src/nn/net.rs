//! The network built from an [`Architecture`] and PyTorch-named weights (BatchNorm folded at
//! load), and its forward pass to the raw head maps.

use super::ops::{carafe, maxpool_same, sigmoid, upsample_nearest, Act, Conv, ConvShape};
use super::tensor::Tensor;
use super::weights::{ParamSource, WeightsError};
use crate::arch::{Architecture, ModuleSpec};

/// yolov5's BatchNorm epsilon (`initialize_weights`).
pub const BN_EPS: f32 = 0.001;

#[derive(Debug, Clone)]
enum Op {
    Conv(Conv),
    Ghost(Conv, Conv),
    Bottleneck {
        cv1: Conv,
        cv2: Conv,
        add: bool,
    },
    C3 {
        cv1: Conv,
        cv2: Conv,
        cv3: Conv,
        m: Vec<Op>,
    },
    GhostBottleneck {
        conv0: Box<Op>,
        dw: Option<Conv>,
        conv2: Box<Op>,
        shortcut: Option<(Conv, Conv)>,
    },
    Sppf {
        cv1: Conv,
        cv2: Conv,
        k: usize,
    },
    Se {
        fc0: Vec<f32>,
        fc2: Vec<f32>,
        c: usize,
        mid: usize,
    },
    CoordConv(Conv),
    Carafe {
        comp: Conv,
        enc: Conv,
        scale: usize,
        k_up: usize,
    },
    Upsample(usize),
    Concat,
    Detect {
        convs: Vec<Conv>,
        na: usize,
        no: usize,
    },
    Repeat(Vec<Op>),
}

impl Op {
    /// Every convolution of the module, nested ones included.
    fn convs_mut(&mut self, f: &mut dyn FnMut(&mut Conv)) {
        match self {
            Op::Conv(c) | Op::CoordConv(c) => f(c),
            Op::Ghost(a, b) | Op::Bottleneck { cv1: a, cv2: b, .. } | Op::Sppf { cv1: a, cv2: b, .. } => {
                f(a);
                f(b);
            }
            Op::C3 { cv1, cv2, cv3, m } => {
                f(cv1);
                f(cv2);
                f(cv3);
                m.iter_mut().for_each(|op| op.convs_mut(f));
            }
            Op::GhostBottleneck {
                conv0,
                dw,
                conv2,
                shortcut,
            } => {
                conv0.convs_mut(f);
                if let Some(c) = dw {
                    f(c);
                }
                conv2.convs_mut(f);
                if let Some((a, b)) = shortcut {
                    f(a);
                    f(b);
                }
            }
            Op::Carafe { comp, enc, .. } => {
                f(comp);
                f(enc);
            }
            Op::Detect { convs, .. } => convs.iter_mut().for_each(f),
            Op::Repeat(ops) => ops.iter_mut().for_each(|op| op.convs_mut(f)),
            Op::Se { .. } | Op::Upsample(_) | Op::Concat => {}
        }
    }
}

struct Loader<'a> {
    w: &'a dyn ParamSource,
    eps: f32,
}

impl Loader<'_> {
    #[allow(clippy::too_many_arguments)]
    fn conv(
        &self,
        prefix: &str,
        c1: usize,
        c2: usize,
        k: usize,
        s: usize,
        p: usize,
        g: usize,
        act: bool,
    ) -> Result<Conv, WeightsError> {
        let w = self.w.tensor(&format!("{prefix}.conv.weight"), &[c2, c1 / g, k, k])?;
        let bn = |n: &str| self.w.tensor(&format!("{prefix}.bn.{n}"), &[c2]);
        let (gamma, beta, mean, var) = (bn("weight")?, bn("bias")?, bn("running_mean")?, bn("running_var")?);
        let act = if act { Act::Silu } else { Act::None };
        Ok(Conv::folded(
            ConvShape { c1, c2, k, s, p, g },
            &w,
            [&gamma, &beta, &mean, &var],
            self.eps,
            act,
        ))
    }

    fn conv_bias(&self, prefix: &str, c1: usize, c2: usize, k: usize, p: usize) -> Result<Conv, WeightsError> {
        Ok(Conv::new(
            ConvShape {
                c1,
                c2,
                k,
                s: 1,
                p,
                g: 1,
            },
            self.w.tensor(&format!("{prefix}.weight"), &[c2, c1, k, k])?,
            self.w.tensor(&format!("{prefix}.bias"), &[c2])?,
            Act::None,
        ))
    }

    #[allow(clippy::too_many_arguments)]
    fn ghost(
        &self,
        prefix: &str,
        c1: usize,
        c2: usize,
        k: usize,
        s: usize,
        g: usize,
        act: bool,
    ) -> Result<Op, WeightsError> {
        let c_ = c2 / 2;
        Ok(Op::Ghost(
            self.conv(&format!("{prefix}.cv1"), c1, c_, k, s, k / 2, g, act)?,
            self.conv(&format!("{prefix}.cv2"), c_, c_, 5, 1, 2, c_, act)?,
        ))
    }

    fn ghost_bottleneck(&self, prefix: &str, c1: usize, c2: usize, k: usize, s: usize) -> Result<Op, WeightsError> {
        let c_ = c2 / 2;
        let dw = if s == 2 {
            Some(self.conv(&format!("{prefix}.conv.1"), c_, c_, k, s, k / 2, c_, false)?)
        } else {
            None
        };
        let shortcut = if s == 2 {
            Some((
                self.conv(&format!("{prefix}.shortcut.0"), c1, c1, k, s, k / 2, c1, false)?,
                self.conv(&format!("{prefix}.shortcut.1"), c1, c2, 1, 1, 0, 1, false)?,
            ))
        } else {
            None
        };
        Ok(Op::GhostBottleneck {
            conv0: Box::new(self.ghost(&format!("{prefix}.conv.0"), c1, c_, 1, 1, 1, true)?),
            dw,
            conv2: Box::new(self.ghost(&format!("{prefix}.conv.2"), c_, c2, 1, 1, 1, false)?),
            shortcut,
        })
    }

    fn op(&self, prefix: &str, m: &ModuleSpec) -> Result<Op, WeightsError> {
        Ok(match m {
            ModuleSpec::Conv {
                c1,
                c2,
                k,
                s,
                p,
                g,
                act,
            } => Op::Conv(self.conv(prefix, *c1, *c2, *k, *s, *p, *g, *act)?),
            ModuleSpec::Conv2d { c1, c2, k, p, .. } => Op::Conv(self.conv_bias(prefix, *c1, *c2, *k, *p)?),
            ModuleSpec::GhostConv { c1, c2, k, s, g, act } => self.ghost(prefix, *c1, *c2, *k, *s, *g, *act)?,
            ModuleSpec::CoordConv { c1, c2, k, s } => {
                Op::CoordConv(self.conv(&format!("{prefix}.conv"), c1 + 2, *c2, *k, *s, k / 2, 1, true)?)
            }
            ModuleSpec::Bottleneck { c1, c2, shortcut, g, e } => {
                let c_ = (*c2 as f64 * e) as usize;
                Op::Bottleneck {
                    cv1: self.conv(&format!("{prefix}.cv1"), *c1, c_, 1, 1, 0, 1, true)?,
                    cv2: self.conv(&format!("{prefix}.cv2"), c_, *c2, 3, 1, 1, *g, true)?,
                    add: *shortcut && c1 == c2,
                }
            }
            ModuleSpec::GhostBottleneck { c1, c2, k, s } => self.ghost_bottleneck(prefix, *c1, *c2, *k, *s)?,
            ModuleSpec::C3 {
                c1,
                c2,
                n,
                shortcut,
                g,
                e,
            }
            | ModuleSpec::C3Ghost {
                c1,
                c2,
                n,
                shortcut,
                g,
                e,
            } => {
                let c_ = (*c2 as f64 * e) as usize;
                let ghost = matches!(m, ModuleSpec::C3Ghost { .. });
                let m_ops = (0..*n)
                    .map(|j| {
                        let p = format!("{prefix}.m.{j}");
                        if ghost {
                            self.ghost_bottleneck(&p, c_, c_, 3, 1)
                        } else {
                            self.op(
                                &p,
                                &ModuleSpec::Bottleneck {
                                    c1: c_,
                                    c2: c_,
                                    shortcut: *shortcut,
                                    g: *g,
                                    e: 1.0,
                                },
                            )
                        }
                    })
                    .collect::<Result<_, _>>()?;
                Op::C3 {
                    cv1: self.conv(&format!("{prefix}.cv1"), *c1, c_, 1, 1, 0, 1, true)?,
                    cv2: self.conv(&format!("{prefix}.cv2"), *c1, c_, 1, 1, 0, 1, true)?,
                    cv3: self.conv(&format!("{prefix}.cv3"), 2 * c_, *c2, 1, 1, 0, 1, true)?,
                    m: m_ops,
                }
            }
            ModuleSpec::Sppf { c1, c2, k } => Op::Sppf {
                cv1: self.conv(&format!("{prefix}.cv1"), *c1, c1 / 2, 1, 1, 0, 1, true)?,
                cv2: self.conv(&format!("{prefix}.cv2"), c1 / 2 * 4, *c2, 1, 1, 0, 1, true)?,
                k: *k,
            },
            ModuleSpec::Se { c, reduction } => {
                let mid = c / reduction;
                Op::Se {
                    fc0: self.w.tensor(&format!("{prefix}.fc.0.weight"), &[mid, *c])?,
                    fc2: self.w.tensor(&format!("{prefix}.fc.2.weight"), &[*c, mid])?,
                    c: *c,
                    mid,
                }
            }
            ModuleSpec::Carafe {
                c,
                scale,
                k_up,
                k_enc,
                c_mid,
            } => Op::Carafe {
                comp: self.conv_bias(&format!("{prefix}.comp"), *c, *c_mid, 1, 0)?,
                enc: self.conv_bias(
                    &format!("{prefix}.enc"),
                    *c_mid,
                    scale * scale * k_up * k_up,
                    *k_enc,
                    k_enc / 2,
                )?,
                scale: *scale,
                k_up: *k_up,
            },
            ModuleSpec::Upsample { scale } => Op::Upsample(*scale),
            ModuleSpec::Concat => Op::Concat,
            ModuleSpec::Detect { nc, na, ch } => {
                let no = nc + 5;
                Op::Detect {
                    convs: ch
                        .iter()
                        .enumerate()
                        .map(|(k, &c)| self.conv_bias(&format!("{prefix}.m.{k}"), c, na * no, 1, 0))
                        .collect::<Result<_, _>>()?,
                    na: *na,
                    no,
                }
            }
            ModuleSpec::Repeat(ms) => Op::Repeat(
                ms.iter()
                    .enumerate()
                    .map(|(j, sub)| self.op(&format!("{prefix}.{j}"), sub))
                    .collect::<Result<_, _>>()?,
            ),
        })
    }
}

/// Add the CoordConv channels: row coordinate then column coordinate, each in [-1, 1].
fn add_coords(x: &Tensor) -> Tensor {
    let coord = |i: usize, n: usize| {
        if n > 1 {
            i as f32 / (n - 1) as f32 * 2.0 - 1.0
        } else {
            0.0
        }
    };
    let mut data = x.data.clone();
    data.extend((0..x.h).flat_map(|y| std::iter::repeat_n(coord(y, x.h), x.w)));
    data.extend((0..x.h).flat_map(|_| (0..x.w).map(|xx| coord(xx, x.w))));
    Tensor::from_vec(x.c + 2, x.h, x.w, data)
}

impl Op {
    fn forward(&self, inputs: &[&Tensor]) -> Tensor {
        let x = inputs[0];
        match self {
            Op::Conv(c) => c.forward(x),
            Op::Ghost(cv1, cv2) => {
                // The cheap half is appended to the primary one, which is made with room for
                // it: one copy of half the output instead of a concatenation's copy of all.
                let (ho, wo) = cv1.out_size(x.h, x.w);
                let mut y = cv1.forward_reserving(x, cv2.c2 * ho * wo);
                let z = cv2.forward(&y);
                y.append(&z);
                y
            }
            Op::Bottleneck { cv1, cv2, add } => {
                let mut y = cv2.forward(&cv1.forward(x));
                if *add {
                    y.data.iter_mut().zip(&x.data).for_each(|(a, b)| *a += b);
                }
                y
            }
            Op::C3 { cv1, cv2, cv3, m } => {
                let mut y = cv1.forward(x);
                for op in m {
                    y = op.forward(&[&y]);
                }
                // Appended rather than concatenated: where the allocator can grow `y` in
                // place, only the second branch is copied.
                y.append(&cv2.forward(x));
                cv3.forward(&y)
            }
            Op::GhostBottleneck {
                conv0,
                dw,
                conv2,
                shortcut,
            } => {
                let mut y = conv0.forward(&[x]);
                if let Some(d) = dw {
                    y = d.forward(&y);
                }
                let mut y = conv2.forward(&[&y]);
                match shortcut {
                    Some((a, b)) => {
                        let s = b.forward(&a.forward(x));
                        y.data.iter_mut().zip(&s.data).for_each(|(u, v)| *u += v);
                    }
                    None => y.data.iter_mut().zip(&x.data).for_each(|(u, v)| *u += v),
                }
                y
            }
            Op::Sppf { cv1, cv2, k } => {
                let a = cv1.forward(x);
                let b = maxpool_same(&a, *k);
                let c = maxpool_same(&b, *k);
                let d = maxpool_same(&c, *k);
                cv2.forward(&Tensor::concat(&[&a, &b, &c, &d]))
            }
            Op::Se { fc0, fc2, c, mid } => {
                let plane = x.h * x.w;
                let mean: Vec<f32> = (0..*c).map(|k| x.plane(k).iter().sum::<f32>() / plane as f32).collect();
                let hidden: Vec<f32> = (0..*mid)
                    .map(|j| {
                        fc0[j * c..(j + 1) * c]
                            .iter()
                            .zip(&mean)
                            .map(|(w, v)| w * v)
                            .sum::<f32>()
                            .max(0.0)
                    })
                    .collect();
                let mut y = x.clone();
                for k in 0..*c {
                    let g = sigmoid(
                        fc2[k * mid..(k + 1) * mid]
                            .iter()
                            .zip(&hidden)
                            .map(|(w, v)| w * v)
                            .sum(),
                    );
                    y.data[k * plane..(k + 1) * plane].iter_mut().for_each(|v| *v *= g);
                }
                y
            }
            Op::CoordConv(c) => c.forward(&add_coords(x)),
            Op::Carafe { comp, enc, scale, k_up } => carafe(x, comp, enc, *scale, *k_up),
            Op::Upsample(s) => upsample_nearest(x, *s),
            Op::Concat => Tensor::concat(inputs),
            Op::Detect { .. } => unreachable!("Detect runs in Network::forward"),
            Op::Repeat(ops) => {
                let mut y = x.clone();
                for op in ops {
                    y = op.forward(&[&y]);
                }
                y
            }
        }
    }
}

/// A raw head map in yolov5's training layout: `(anchor, y, x, [tx, ty, tw, th, obj, classes])`.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadMap {
    pub na: usize,
    pub h: usize,
    pub w: usize,
    pub no: usize,
    pub data: Vec<f32>,
}

pub struct Network {
    pub arch: Architecture,
    ops: Vec<Op>,
    /// Which layer outputs later layers read (kept during the forward pass).
    keep: Vec<bool>,
}

impl Network {
    /// Build with weights; BatchNorm is folded into the convolutions here. Anchors come from
    /// the weights' Detect buffer where they have one (yolov5 keeps autoanchor's there), else
    /// from the architecture.
    pub fn new(mut arch: Architecture, weights: &dyn ParamSource) -> Result<Network, WeightsError> {
        if let Some(buffer) = arch
            .anchor_buffer_name()
            .and_then(|(name, shape)| weights.anchors(&name, &shape))
        {
            arch.set_anchor_buffer(&buffer);
        }
        let loader = Loader {
            w: weights,
            eps: BN_EPS,
        };
        let mut ops = Vec::with_capacity(arch.layers.len());
        let mut problems = Vec::new();
        for l in &arch.layers {
            match loader.op(&format!("model.{}", l.index), &l.module) {
                Ok(op) => ops.push(op),
                Err(e) => {
                    problems.push(e.to_string());
                    ops.push(Op::Concat);
                }
            }
        }
        if !problems.is_empty() {
            let n = problems.len();
            problems.truncate(5);
            return Err(WeightsError::Mismatch(format!(
                "{n} layer(s) do not fit, first: {}",
                problems.join("; ")
            )));
        }
        let mut keep = vec![false; arch.layers.len()];
        for l in &arch.layers {
            for &f in &l.from {
                if f + 1 != l.index {
                    keep[f] = true;
                }
            }
        }
        Ok(Network { arch, ops, keep })
    }

    /// Run the convolutions' products in bf16 on AMX tiles (fp32 sums; ~0.4% error per
    /// product, see `ops::amx`) where the CPU has AMX; returns whether it does. The default
    /// stays exact fp32.
    pub fn use_bf16(&mut self) -> bool {
        if !super::ops::amx::available() {
            return false;
        }
        for op in &mut self.ops {
            op.convs_mut(&mut |c| c.use_bf16());
        }
        true
    }

    /// Run an image (3 x H x W, RGB in 0..1) to the raw head maps (P3, P4, P5). H and W must be
    /// multiples of 32, the largest stride (callers check: letterbox pads to it; other sizes
    /// make the concatenations' maps disagree and panic).
    pub fn forward(&self, image: &Tensor) -> Vec<HeadMap> {
        self.run(image, |_, _| {})
    }

    /// [`Network::forward`], also returning each layer's wall time in ms (the profile behind
    /// `gyslam bench detect --layers`).
    pub fn forward_timed(&self, image: &Tensor) -> (Vec<HeadMap>, Vec<f64>) {
        let mut ms = vec![0.0; self.ops.len()];
        let maps = self.run(image, |i, t| ms[i] = t.as_secs_f64() * 1e3);
        (maps, ms)
    }

    /// The forward pass; `timed(i, t)` hears how long layer i took.
    fn run(&self, image: &Tensor, mut timed: impl FnMut(usize, std::time::Duration)) -> Vec<HeadMap> {
        let mut saved: Vec<Option<Tensor>> = vec![None; self.ops.len()];
        let mut prev: Option<Tensor> = None;
        for (i, (op, layer)) in self.ops.iter().zip(&self.arch.layers).enumerate() {
            // A layer's input is the previous layer's output, or one that `keep` told us to save.
            let input = |f: usize| {
                if f + 1 == i {
                    prev.as_ref().unwrap()
                } else {
                    saved[f].as_ref().unwrap()
                }
            };
            let start = std::time::Instant::now();
            if let Op::Detect { convs, na, no } = op {
                let maps = layer
                    .from
                    .iter()
                    .zip(convs)
                    .map(|(&f, conv)| {
                        let y = conv.forward(input(f));
                        let (h, w) = (y.h, y.w);
                        let mut data = vec![0.0f32; na * h * w * no];
                        for a in 0..*na {
                            for o in 0..*no {
                                let src = y.plane(a * no + o);
                                for p in 0..h * w {
                                    data[(a * h * w + p) * no + o] = src[p];
                                }
                            }
                        }
                        HeadMap {
                            na: *na,
                            h,
                            w,
                            no: *no,
                            data,
                        }
                    })
                    .collect();
                timed(i, start.elapsed());
                return maps;
            }
            let out = {
                let inputs: Vec<&Tensor> = if i == 0 {
                    vec![image]
                } else {
                    layer.from.iter().map(|&f| input(f)).collect()
                };
                op.forward(&inputs)
            };
            timed(i, start.elapsed());
            if let Some(p) = prev.take() {
                if self.keep[i - 1] {
                    saved[i - 1] = Some(p);
                }
            }
            prev = Some(out);
        }
        Vec::new()
    }
}

//! A tape of the operations one training forward pass ran, on batches (NCHW f32), and the
//! backward pass over it in reverse. Only the operations the YOLOv5/GY modules are made of
//! exist here, each with a hand-written gradient (checked against finite differences in the
//! tests), because the general autodiff libraries measured here were 10-40x slower on
//! depthwise convolutions than this needs (issue 5's table).

use super::carafe_grad::{self, CarafeGeom};
use super::conv_grad::{self, ConvGeom};
use super::kernels;
use super::params::{Bid, ParamStore, Pid};
use rayon::prelude::*;

/// yolov5's BatchNorm momentum (`initialize_weights`).
pub const BN_MOMENTUM: f32 = 0.03;

#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    pub n: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub data: Vec<f32>,
}

impl Batch {
    pub fn zeros(n: usize, c: usize, h: usize, w: usize) -> Batch {
        Batch {
            n,
            c,
            h,
            w,
            data: vec![0.0; n * c * h * w],
        }
    }
    pub fn plane(&self) -> usize {
        self.h * self.w
    }
    fn same_shape(&self) -> Batch {
        Batch::zeros(self.n, self.c, self.h, self.w)
    }
}

/// A value on the tape.
pub type Id = usize;

#[derive(Debug, Clone)]
enum Node {
    Input,
    Conv {
        x: Id,
        w: Pid,
        bias: Option<Pid>,
        geom: ConvGeom,
    },
    BatchNorm {
        x: Id,
        gamma: Pid,
        beta: Pid,
        mean: Vec<f32>,
        inv_std: Vec<f32>,
    },
    Silu(Id),
    Relu(Id),
    Sigmoid(Id),
    Add(Id, Id),
    /// `x * gate` with one gate per image and channel (`gate` is n x c x 1 x 1).
    MulChannel(Id, Id),
    Concat(Vec<Id>),
    /// Stride-1 max-pool with `k / 2` padding; the flat input index of each output's maximum.
    MaxPool(Id, Vec<u32>),
    GlobalAvgPool(Id),
    Upsample(Id, usize),
    /// The two CoordConv channels appended (constants: no gradient).
    Coords(Id),
    /// CARAFE reassembly of `x` with the encoder's raw kernels; the softmax weights are kept.
    Carafe {
        x: Id,
        kernels: Id,
        scale: usize,
        k_up: usize,
        weights: Vec<f32>,
    },
}

/// Seconds spent per kind of operation, forward and backward (when profiling).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OpTimes {
    pub forward: std::collections::BTreeMap<&'static str, f64>,
    pub backward: std::collections::BTreeMap<&'static str, f64>,
}

impl Node {
    fn kind(&self) -> &'static str {
        match self {
            Node::Input => "input",
            Node::Conv { geom, .. } if geom.g > 1 && geom.g == geom.c1 => "conv depthwise",
            Node::Conv { geom, .. } if geom.k == 1 => "conv 1x1",
            Node::Conv { .. } => "conv kxk",
            Node::BatchNorm { .. } => "batchnorm",
            Node::Silu(_) | Node::Relu(_) | Node::Sigmoid(_) => "activation",
            Node::Add(..) | Node::MulChannel(..) => "add / scale",
            Node::Concat(_) => "concat",
            Node::MaxPool(..) | Node::GlobalAvgPool(_) => "pooling",
            Node::Upsample(..) | Node::Coords(_) => "upsample / coords",
            Node::Carafe { .. } => "carafe reassembly",
        }
    }
}

/// One forward pass: every value it made and how.
pub struct Graph {
    nodes: Vec<Node>,
    values: Vec<Batch>,
    /// BatchNorm with batch statistics (and running-statistics updates) when training; with the
    /// running statistics otherwise.
    pub train: bool,
    /// Running-statistics updates `(mean buffer, var buffer, batch mean, unbiased batch var)`,
    /// applied by [`Graph::apply_running_stats`].
    running: Vec<(Bid, Bid, Vec<f32>, Vec<f32>)>,
    /// Per-kind times, when asked for (`Graph::profiled`).
    times: Option<std::cell::RefCell<OpTimes>>,
    /// When the previous value was pushed: a forward operation's time is the time since.
    last_push: std::time::Instant,
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

impl Graph {
    pub fn new(train: bool) -> Graph {
        Graph {
            nodes: Vec::new(),
            values: Vec::new(),
            train,
            running: Vec::new(),
            times: None,
            last_push: std::time::Instant::now(),
        }
    }

    /// A graph that records how long each kind of operation takes.
    pub fn profiled(train: bool) -> Graph {
        Graph {
            times: Some(Default::default()),
            ..Graph::new(train)
        }
    }

    pub fn times(&self) -> Option<OpTimes> {
        self.times.as_ref().map(|t| t.borrow().clone())
    }

    pub fn value(&self, id: Id) -> &Batch {
        &self.values[id]
    }

    fn push(&mut self, node: Node, value: Batch) -> Id {
        if let Some(t) = &self.times {
            *t.borrow_mut().forward.entry(node.kind()).or_default() += self.last_push.elapsed().as_secs_f64();
        }
        self.last_push = std::time::Instant::now();
        self.nodes.push(node);
        self.values.push(value);
        self.values.len() - 1
    }

    pub fn input(&mut self, x: Batch) -> Id {
        self.push(Node::Input, x)
    }

    #[allow(clippy::too_many_arguments)]
    pub fn conv(
        &mut self,
        p: &ParamStore,
        x: Id,
        w: Pid,
        bias: Option<Pid>,
        k: usize,
        s: usize,
        pad: usize,
        g: usize,
    ) -> Id {
        let xv = &self.values[x];
        let c2 = p.params[w].shape[0];
        let geom = ConvGeom {
            c1: xv.c,
            c2,
            k,
            s,
            p: pad,
            g,
            h: xv.h,
            w: xv.w,
        };
        let y = conv_grad::forward(
            xv,
            &p.params[w].value,
            bias.map(|b| p.params[b].value.as_slice()),
            &geom,
        );
        self.push(Node::Conv { x, w, bias, geom }, y)
    }

    /// BatchNorm2d (eps 1e-3 as yolov5 sets it).
    pub fn batch_norm(&mut self, p: &ParamStore, x: Id, gamma: Pid, beta: Pid, running: (Bid, Bid)) -> Id {
        let eps = crate::nn::net::BN_EPS;
        let xv = &self.values[x];
        let (n, c, plane) = (xv.n, xv.c, xv.plane());
        let (mean, var) = if self.train {
            let m = (n * plane) as f64;
            let stats: Vec<(f32, f32, f32)> = (0..c)
                .into_par_iter()
                .map(|ch| {
                    let (mut s, mut s2) = (0.0f64, 0.0f64);
                    for i in 0..n {
                        let (a, b) = kernels::plane_stats(&xv.data[(i * c + ch) * plane..][..plane]);
                        s += a;
                        s2 += b;
                    }
                    let mean = s / m;
                    let var = (s2 / m - mean * mean).max(0.0);
                    let unbiased = if m > 1.0 { var * m / (m - 1.0) } else { var };
                    (mean as f32, var as f32, unbiased as f32)
                })
                .collect();
            let mean: Vec<f32> = stats.iter().map(|s| s.0).collect();
            let var: Vec<f32> = stats.iter().map(|s| s.1).collect();
            self.running
                .push((running.0, running.1, mean.clone(), stats.iter().map(|s| s.2).collect()));
            (mean, var)
        } else {
            (p.buffers[running.0].value.clone(), p.buffers[running.1].value.clone())
        };
        let inv_std: Vec<f32> = var.iter().map(|v| 1.0 / (v + eps).sqrt()).collect();
        let (g, b) = (&p.params[gamma].value, &p.params[beta].value);
        let mut y = xv.same_shape();
        y.data
            .par_chunks_mut(plane)
            .zip(xv.data.par_chunks(plane))
            .enumerate()
            .for_each(|(k, (out, src))| {
                let ch = k % c;
                let (scale, shift) = (g[ch] * inv_std[ch], b[ch] - mean[ch] * g[ch] * inv_std[ch]);
                kernels::affine(out, src, scale, shift);
            });
        self.push(
            Node::BatchNorm {
                x,
                gamma,
                beta,
                mean,
                inv_std,
            },
            y,
        )
    }

    /// Fold the batch statistics of this pass into the running ones (PyTorch's update).
    pub fn apply_running_stats(&mut self, p: &mut ParamStore) {
        for (rm, rv, mean, var) in self.running.drain(..) {
            for (r, m) in p.buffers[rm].value.iter_mut().zip(&mean) {
                *r = (1.0 - BN_MOMENTUM) * *r + BN_MOMENTUM * m;
            }
            for (r, v) in p.buffers[rv].value.iter_mut().zip(&var) {
                *r = (1.0 - BN_MOMENTUM) * *r + BN_MOMENTUM * v;
            }
        }
    }

    fn map(&mut self, x: Id, node: Node, f: impl Fn(f32) -> f32 + Sync) -> Id {
        let mut y = self.values[x].clone();
        y.data
            .par_chunks_mut(4096)
            .for_each(|c| c.iter_mut().for_each(|v| *v = f(*v)));
        self.push(node, y)
    }

    pub fn silu(&mut self, x: Id) -> Id {
        let mut y = self.values[x].clone();
        y.data.par_chunks_mut(4096).for_each(kernels::silu_in_place);
        self.push(Node::Silu(x), y)
    }
    pub fn relu(&mut self, x: Id) -> Id {
        self.map(x, Node::Relu(x), |v| v.max(0.0))
    }
    pub fn sigmoid(&mut self, x: Id) -> Id {
        self.map(x, Node::Sigmoid(x), sigmoid)
    }

    pub fn add(&mut self, a: Id, b: Id) -> Id {
        let mut y = self.values[a].clone();
        y.data.iter_mut().zip(&self.values[b].data).for_each(|(u, v)| *u += v);
        self.push(Node::Add(a, b), y)
    }

    pub fn mul_channel(&mut self, x: Id, gate: Id) -> Id {
        let mut y = self.values[x].clone();
        let g = &self.values[gate].data;
        let plane = y.plane();
        y.data
            .chunks_mut(plane)
            .zip(g)
            .for_each(|(c, &s)| c.iter_mut().for_each(|v| *v *= s));
        self.push(Node::MulChannel(x, gate), y)
    }

    pub fn concat(&mut self, parts: &[Id]) -> Id {
        let first = &self.values[parts[0]];
        let (n, h, w) = (first.n, first.h, first.w);
        let c: usize = parts.iter().map(|&p| self.values[p].c).sum();
        let mut y = Batch::zeros(n, c, h, w);
        let plane = h * w;
        let values = &self.values;
        y.data.par_chunks_mut(c * plane).enumerate().for_each(|(i, out)| {
            let mut off = 0;
            for &p in parts {
                let v = &values[p];
                let len = v.c * plane;
                out[off..off + len].copy_from_slice(&v.data[i * len..][..len]);
                off += len;
            }
        });
        self.push(Node::Concat(parts.to_vec()), y)
    }

    pub fn max_pool(&mut self, x: Id, k: usize) -> Id {
        let xv = &self.values[x];
        let (h, w, r) = (xv.h, xv.w, (k / 2) as isize);
        let plane = h * w;
        let mut y = xv.same_shape();
        let mut arg = vec![0u32; xv.data.len()];
        y.data
            .par_chunks_mut(plane)
            .zip(arg.par_chunks_mut(plane))
            .enumerate()
            .for_each(|(pi, (out, am))| {
                let src = &xv.data[pi * plane..][..plane];
                for yy in 0..h as isize {
                    for xx in 0..w as isize {
                        let (mut best, mut at) = (f32::NEG_INFINITY, 0usize);
                        for sy in (yy - r).max(0)..(yy + r + 1).min(h as isize) {
                            for sx in (xx - r).max(0)..(xx + r + 1).min(w as isize) {
                                let idx = sy as usize * w + sx as usize;
                                if src[idx] > best {
                                    best = src[idx];
                                    at = idx;
                                }
                            }
                        }
                        let o = yy as usize * w + xx as usize;
                        out[o] = best;
                        am[o] = (pi * plane + at) as u32;
                    }
                }
            });
        self.push(Node::MaxPool(x, arg), y)
    }

    pub fn global_avg_pool(&mut self, x: Id) -> Id {
        let xv = &self.values[x];
        let plane = xv.plane() as f32;
        let data = xv
            .data
            .chunks(xv.plane())
            .map(|c| c.iter().sum::<f32>() / plane)
            .collect();
        let y = Batch {
            n: xv.n,
            c: xv.c,
            h: 1,
            w: 1,
            data,
        };
        self.push(Node::GlobalAvgPool(x), y)
    }

    pub fn upsample(&mut self, x: Id, s: usize) -> Id {
        let xv = &self.values[x];
        let (h2, w2) = (xv.h * s, xv.w * s);
        let mut y = Batch::zeros(xv.n, xv.c, h2, w2);
        for (dst, src) in y.data.chunks_mut(h2 * w2).zip(xv.data.chunks(xv.plane())) {
            for i in 0..h2 {
                for j in 0..w2 {
                    dst[i * w2 + j] = src[(i / s) * xv.w + j / s];
                }
            }
        }
        self.push(Node::Upsample(x, s), y)
    }

    /// Append CoordConv's row and column channels (each in [-1, 1]), as the inference path does.
    pub fn coords(&mut self, x: Id) -> Id {
        let xv = &self.values[x];
        let (h, w, plane) = (xv.h, xv.w, xv.plane());
        let coord = |i: usize, n: usize| {
            if n > 1 {
                i as f32 / (n - 1) as f32 * 2.0 - 1.0
            } else {
                0.0
            }
        };
        let mut y = Batch::zeros(xv.n, xv.c + 2, h, w);
        for i in 0..xv.n {
            let dst = &mut y.data[i * (xv.c + 2) * plane..][..(xv.c + 2) * plane];
            dst[..xv.c * plane].copy_from_slice(&xv.data[i * xv.c * plane..][..xv.c * plane]);
            for yy in 0..h {
                for xx in 0..w {
                    dst[xv.c * plane + yy * w + xx] = coord(yy, h);
                    dst[(xv.c + 1) * plane + yy * w + xx] = coord(xx, w);
                }
            }
        }
        self.push(Node::Coords(x), y)
    }

    /// CARAFE reassembly: `kernels` (n x s^2 k^2 x h x w, the encoder's raw output) are
    /// pixel-shuffled and soft-maxed per output pixel, then weight `x`'s k x k neighbourhood.
    pub fn carafe(&mut self, x: Id, kernels: Id, scale: usize, k_up: usize) -> Id {
        let (xv, kv) = (&self.values[x], &self.values[kernels]);
        let (h, w, taps) = (xv.h, xv.w, k_up * k_up);
        let (h2, w2) = (h * scale, w * scale);
        let geom = CarafeGeom { h, w, scale, k_up };
        // weights[i][t][oy][ox]
        let mut weights = vec![0.0f32; xv.n * taps * h2 * w2];
        weights.par_chunks_mut(taps * h2 * w2).enumerate().for_each(|(i, wi)| {
            wi.copy_from_slice(&carafe_grad::softmax_weights(
                &kv.data[i * kv.c * h * w..][..kv.c * h * w],
                &geom,
            ));
        });
        let mut y = Batch::zeros(xv.n, xv.c, h2, w2);
        y.data.par_chunks_mut(h2 * w2).enumerate().for_each(|(pi, dst)| {
            let i = pi / xv.c;
            let wi = &weights[i * taps * h2 * w2..][..taps * h2 * w2];
            carafe_grad::reassemble(&xv.data[pi * h * w..][..h * w], wi, &geom, dst);
        });
        self.push(
            Node::Carafe {
                x,
                kernels,
                scale,
                k_up,
                weights,
            },
            y,
        )
    }

    /// Back-propagate `seeds` (d loss / d value) through the tape, adding into the parameters'
    /// gradients. Returns the gradients that reached the inputs (except through convolutions,
    /// which skip `dx` for inputs: images need none).
    pub fn backward(&self, p: &mut ParamStore, seeds: Vec<(Id, Batch)>) -> Vec<(Id, Batch)> {
        let mut reached = Vec::new();
        let mut grads: Vec<Option<Batch>> = vec![None; self.values.len()];
        for (id, g) in seeds {
            accumulate(&mut grads[id], g);
        }
        for id in (0..self.nodes.len()).rev() {
            let Some(gy) = grads[id].take() else { continue };
            let started = std::time::Instant::now();
            match &self.nodes[id] {
                Node::Input => reached.push((id, gy)),
                Node::Conv { x, w, bias, geom } => {
                    let need_dx = !matches!(self.nodes[*x], Node::Input);
                    let (dx, dw, db) = conv_grad::backward(&self.values[*x], &p.params[*w].value, &gy, geom, need_dx);
                    add_into(&mut p.params[*w].grad, &dw);
                    if let Some(b) = bias {
                        add_into(&mut p.params[*b].grad, &db);
                    }
                    if let Some(dx) = dx {
                        accumulate(&mut grads[*x], dx);
                    }
                }
                Node::BatchNorm {
                    x,
                    gamma,
                    beta,
                    mean,
                    inv_std,
                } => {
                    let dx = self.batch_norm_backward(p, *x, *gamma, *beta, mean, inv_std, &gy);
                    accumulate(&mut grads[*x], dx);
                }
                Node::Silu(x) => {
                    let xv = &self.values[*x];
                    let mut dx = gy;
                    dx.data
                        .par_chunks_mut(4096)
                        .zip(xv.data.par_chunks(4096))
                        .for_each(|(d, v)| kernels::silu_backward(d, v));
                    accumulate(&mut grads[*x], dx);
                }
                Node::Relu(x) => {
                    let mut dx = gy;
                    dx.data
                        .iter_mut()
                        .zip(&self.values[*x].data)
                        .for_each(|(d, &v)| *d = if v > 0.0 { *d } else { 0.0 });
                    accumulate(&mut grads[*x], dx);
                }
                Node::Sigmoid(x) => {
                    let mut dx = gy;
                    dx.data
                        .iter_mut()
                        .zip(&self.values[id].data)
                        .for_each(|(d, &y)| *d *= y * (1.0 - y));
                    accumulate(&mut grads[*x], dx);
                }
                Node::Add(a, b) => {
                    accumulate(&mut grads[*a], gy.clone());
                    accumulate(&mut grads[*b], gy);
                }
                Node::MulChannel(x, gate) => {
                    let (xv, gv) = (&self.values[*x], &self.values[*gate]);
                    let plane = xv.plane();
                    let mut dgate = gv.same_shape();
                    let mut dx = gy.clone();
                    for (k, (d, xs)) in dx.data.chunks_mut(plane).zip(xv.data.chunks(plane)).enumerate() {
                        let gyk = &gy.data[k * plane..][..plane];
                        dgate.data[k] = gyk.iter().zip(xs).map(|(a, b)| a * b).sum();
                        d.iter_mut().for_each(|v| *v *= gv.data[k]);
                    }
                    accumulate(&mut grads[*x], dx);
                    accumulate(&mut grads[*gate], dgate);
                }
                Node::Concat(parts) => {
                    let plane = gy.plane();
                    let mut off_c = 0;
                    for &part in parts {
                        let v = &self.values[part];
                        let mut d = v.same_shape();
                        let len = v.c * plane;
                        d.data.par_chunks_mut(len).enumerate().for_each(|(i, di)| {
                            di.copy_from_slice(&gy.data[(i * gy.c + off_c) * plane..][..len]);
                        });
                        off_c += v.c;
                        accumulate(&mut grads[part], d);
                    }
                }
                Node::MaxPool(x, arg) => {
                    let mut dx = self.values[*x].same_shape();
                    for (g, &a) in gy.data.iter().zip(arg) {
                        dx.data[a as usize] += g;
                    }
                    accumulate(&mut grads[*x], dx);
                }
                Node::GlobalAvgPool(x) => {
                    let mut dx = self.values[*x].same_shape();
                    let plane = dx.plane();
                    for (d, &g) in dx.data.chunks_mut(plane).zip(&gy.data) {
                        d.fill(g / plane as f32);
                    }
                    accumulate(&mut grads[*x], dx);
                }
                Node::Upsample(x, s) => {
                    let mut dx = self.values[*x].same_shape();
                    let (w, w2) = (dx.w, dx.w * s);
                    let h2 = dx.h * s;
                    for (d, g) in dx.data.chunks_mut(dx.h * w).zip(gy.data.chunks(h2 * w2)) {
                        for i in 0..h2 {
                            for j in 0..w2 {
                                d[(i / s) * w + j / s] += g[i * w2 + j];
                            }
                        }
                    }
                    accumulate(&mut grads[*x], dx);
                }
                Node::Coords(x) => {
                    let xv = &self.values[*x];
                    let len = xv.c * xv.plane();
                    let mut dx = xv.same_shape();
                    for i in 0..xv.n {
                        dx.data[i * len..][..len].copy_from_slice(&gy.data[i * (len + 2 * xv.plane())..][..len]);
                    }
                    accumulate(&mut grads[*x], dx);
                }
                Node::Carafe {
                    x,
                    kernels,
                    scale,
                    k_up,
                    weights,
                } => {
                    let (dx, dk) = self.carafe_backward(*x, *kernels, *scale, *k_up, weights, &gy);
                    accumulate(&mut grads[*x], dx);
                    accumulate(&mut grads[*kernels], dk);
                }
            }
            if let Some(t) = &self.times {
                *t.borrow_mut().backward.entry(self.nodes[id].kind()).or_default() += started.elapsed().as_secs_f64();
            }
        }
        reached
    }

    #[allow(clippy::too_many_arguments)]
    fn batch_norm_backward(
        &self,
        p: &mut ParamStore,
        x: Id,
        gamma: Pid,
        beta: Pid,
        mean: &[f32],
        inv_std: &[f32],
        gy: &Batch,
    ) -> Batch {
        let xv = &self.values[x];
        let (n, c, plane) = (xv.n, xv.c, xv.plane());
        let g = p.params[gamma].value.clone();
        // Per channel: sum dy and sum dy * xhat.
        let sums: Vec<(f64, f64)> = (0..c)
            .into_par_iter()
            .map(|ch| {
                let (mut sd, mut sdx) = (0.0f64, 0.0f64);
                for i in 0..n {
                    let o = (i * c + ch) * plane;
                    let (a, b) = kernels::bn_sums(&gy.data[o..o + plane], &xv.data[o..o + plane], mean[ch]);
                    sd += a as f64;
                    sdx += (b * inv_std[ch]) as f64;
                }
                (sd, sdx)
            })
            .collect();
        for (ch, &(sd, sdx)) in sums.iter().enumerate() {
            p.params[beta].grad[ch] += sd as f32;
            p.params[gamma].grad[ch] += sdx as f32;
        }
        let mut dx = xv.same_shape();
        let m = (n * plane) as f32;
        let train = self.train;
        dx.data.par_chunks_mut(plane).enumerate().for_each(|(k, d)| {
            let ch = k % c;
            let o = k * plane;
            let scale = g[ch] * inv_std[ch];
            if train {
                // dy - mean(dy) - xhat * mean(dy xhat), with xhat = (x - mean) * istd.
                let (sd, sdx) = (sums[ch].0 as f32 / m, sums[ch].1 as f32 / m);
                let b = sdx * inv_std[ch];
                let a = sd - mean[ch] * b;
                kernels::bn_backward(d, &gy.data[o..o + plane], &xv.data[o..o + plane], scale, a, b);
            } else {
                d.iter_mut()
                    .zip(&gy.data[o..o + plane])
                    .for_each(|(d, &gyv)| *d = scale * gyv);
            }
        });
        dx
    }

    fn carafe_backward(
        &self,
        x: Id,
        kernels: Id,
        scale: usize,
        k_up: usize,
        weights: &[f32],
        gy: &Batch,
    ) -> (Batch, Batch) {
        let (xv, kv) = (&self.values[x], &self.values[kernels]);
        let (c, h, w, taps) = (xv.c, xv.h, xv.w, k_up * k_up);
        let (h2, w2) = (h * scale, w * scale);
        let geom = CarafeGeom { h, w, scale, k_up };
        let mut dx = xv.same_shape();
        let mut dk = kv.same_shape();
        dx.data
            .par_chunks_mut(c * h * w)
            .zip(dk.data.par_chunks_mut(kv.c * h * w))
            .enumerate()
            .for_each(|(i, (dxi, dki))| {
                let wi = &weights[i * taps * h2 * w2..][..taps * h2 * w2];
                // d loss / d weight, per tap and output pixel, summed over channels.
                let mut dwt = vec![0.0f32; taps * h2 * w2];
                for ch in 0..c {
                    carafe_grad::reassemble_backward(
                        &xv.data[(i * c + ch) * h * w..][..h * w],
                        wi,
                        &gy.data[(i * c + ch) * h2 * w2..][..h2 * w2],
                        &geom,
                        &mut dwt,
                        &mut dxi[ch * h * w..][..h * w],
                    );
                }
                carafe_grad::kernels_gradient(wi, &dwt, &geom, dki);
            });
        (dx, dk)
    }
}

fn add_into(dst: &mut [f32], src: &[f32]) {
    dst.par_chunks_mut(1 << 14)
        .zip(src.par_chunks(1 << 14))
        .for_each(|(a, b)| a.iter_mut().zip(b).for_each(|(a, &b)| *a += b));
}

fn accumulate(slot: &mut Option<Batch>, g: Batch) {
    match slot {
        Some(s) => add_into(&mut s.data, &g.data),
        None => *slot = Some(g),
    }
}

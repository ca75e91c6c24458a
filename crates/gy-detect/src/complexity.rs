//! Parameter and FLOP counts as yolov5's `model_info()` reports them: parameters of the
//! training model and of the BatchNorm-fused one, and GFLOPs from thop 0.1.1's rules on the
//! fused model with a 1x3x32x32 input (32 = the largest stride), MACs x 2, scaled to 640x640.
//!
//! thop's rules: Conv2d `out_numel * cin/groups * k * k` (bias not counted); Linear
//! `in_features * out_numel`; AdaptiveAvgPool2d `(kernel + 1) * out_numel`; nearest Upsample
//! `out_numel`; activations, max-pool, PixelShuffle, Unfold and functional ops 0.

use crate::arch::{Architecture, ModuleSpec};

/// Channels, height, width of a feature map.
type Shape = (usize, usize, usize);

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Complexity {
    /// Parameters of the training model (BatchNorm weight and bias included; running
    /// statistics are buffers, not parameters).
    pub params: u64,
    /// Parameters after folding BatchNorm into the convolutions (each Conv gains a bias).
    pub params_fused: u64,
    /// GFLOPs at 640x640, as model_info prints them.
    pub gflops: f64,
    /// Number of values in the state dict (parameters, BN running statistics, anchors).
    pub state_values: u64,
}

impl Complexity {
    /// Size of the weights stored in fp16 (every state-dict value x 2 bytes), in 10^6 bytes.
    /// yolov5's fp16 `.pt` is a little larger (7.98 MB for GY): it pickles the model object.
    pub fn weight_mb(&self) -> f64 {
        self.state_values as f64 * 2.0 / 1e6
    }
}

#[derive(Default)]
struct Acc {
    params: u64,
    fused: u64,
    macs: f64,
    state: u64,
}

fn conv_out(h: usize, k: usize, s: usize, p: usize) -> usize {
    (h + 2 * p - k) / s + 1
}

impl Acc {
    /// yolov5 Conv: conv without bias + BatchNorm (+ activation).
    fn conv(&mut self, x: Shape, c2: usize, k: usize, s: usize, p: usize, g: usize) -> Shape {
        let (c1, h, w) = x;
        let weights = (c2 * (c1 / g) * k * k) as u64;
        self.params += weights + 2 * c2 as u64;
        self.fused += weights + c2 as u64;
        self.state += weights + 4 * c2 as u64;
        let (ho, wo) = (conv_out(h, k, s, p), conv_out(w, k, s, p));
        self.macs += (c2 * ho * wo) as f64 * ((c1 / g) * k * k) as f64;
        (c2, ho, wo)
    }

    /// A plain Conv2d.
    fn conv2d(&mut self, x: Shape, c2: usize, k: usize, s: usize, p: usize, bias: bool) -> Shape {
        let (c1, h, w) = x;
        let n = (c2 * c1 * k * k + if bias { c2 } else { 0 }) as u64;
        self.params += n;
        self.fused += n;
        self.state += n;
        let (ho, wo) = (conv_out(h, k, s, p), conv_out(w, k, s, p));
        self.macs += (c2 * ho * wo) as f64 * (c1 * k * k) as f64;
        (c2, ho, wo)
    }

    fn ghost(&mut self, x: Shape, c2: usize, k: usize, s: usize, g: usize) -> Shape {
        let c_ = c2 / 2;
        let y = self.conv(x, c_, k, s, k / 2, g);
        self.conv(y, c_, 5, 1, 2, c_);
        (2 * c_, y.1, y.2)
    }

    fn module(&mut self, m: &ModuleSpec, inputs: &[Shape]) -> Shape {
        let x = inputs[0];
        match m {
            ModuleSpec::Conv { c2, k, s, p, g, .. } => self.conv(x, *c2, *k, *s, *p, *g),
            ModuleSpec::Conv2d { c2, k, s, p, bias, .. } => self.conv2d(x, *c2, *k, *s, *p, *bias),
            ModuleSpec::GhostConv { c2, k, s, g, .. } => self.ghost(x, *c2, *k, *s, *g),
            ModuleSpec::CoordConv { c2, k, s, .. } => self.conv((x.0 + 2, x.1, x.2), *c2, *k, *s, k / 2, 1),
            ModuleSpec::Bottleneck { c2, g, e, .. } => {
                let c_ = (*c2 as f64 * e) as usize;
                let y = self.conv(x, c_, 1, 1, 0, 1);
                self.conv(y, *c2, 3, 1, 1, *g)
            }
            ModuleSpec::GhostBottleneck { c2, k, s, .. } => self.ghost_bottleneck(x, *c2, *k, *s),
            ModuleSpec::C3 { c2, n, g, e, .. } | ModuleSpec::C3Ghost { c2, n, g, e, .. } => {
                let c_ = (*c2 as f64 * e) as usize;
                let mut y = self.conv(x, c_, 1, 1, 0, 1);
                self.conv(x, c_, 1, 1, 0, 1);
                for _ in 0..*n {
                    y = match m {
                        ModuleSpec::C3 { .. } => {
                            let z = self.conv(y, c_, 1, 1, 0, 1);
                            self.conv(z, c_, 3, 1, 1, *g)
                        }
                        _ => self.ghost_bottleneck(y, c_, 3, 1),
                    };
                }
                self.conv((2 * c_, y.1, y.2), *c2, 1, 1, 0, 1)
            }
            ModuleSpec::Sppf { c1, c2, .. } => {
                let y = self.conv(x, c1 / 2, 1, 1, 0, 1);
                self.conv((c1 / 2 * 4, y.1, y.2), *c2, 1, 1, 0, 1)
            }
            ModuleSpec::Se { c, reduction } => {
                let mid = c / reduction;
                // AdaptiveAvgPool2d(1): kernel = H * W.
                self.macs += ((x.1 * x.2 + 1) * c) as f64;
                let weights = 2 * (c * mid) as u64;
                self.params += weights;
                self.fused += weights;
                self.state += weights;
                self.macs += (c * mid) as f64 + (mid * c) as f64;
                x
            }
            ModuleSpec::Carafe {
                c,
                scale,
                k_up,
                k_enc,
                c_mid,
            } => {
                let y = self.conv2d(x, *c_mid, 1, 1, 0, true);
                self.conv2d(y, scale * scale * k_up * k_up, *k_enc, 1, k_enc / 2, true);
                let out = (*c, x.1 * scale, x.2 * scale);
                // The nearest up-sampling of the input CARAFE keeps as a module.
                self.macs += (out.0 * out.1 * out.2) as f64;
                out
            }
            ModuleSpec::Upsample { scale } => {
                let out = (x.0, x.1 * scale, x.2 * scale);
                self.macs += (out.0 * out.1 * out.2) as f64;
                out
            }
            ModuleSpec::Concat => (inputs.iter().map(|s| s.0).sum(), x.1, x.2),
            ModuleSpec::Detect { nc, na, .. } => {
                for &inp in inputs {
                    self.conv2d(inp, na * (nc + 5), 1, 1, 0, true);
                }
                (na * (nc + 5), 0, 0)
            }
            ModuleSpec::Repeat(ms) => {
                let mut y = x;
                for sub in ms {
                    y = self.module(sub, &[y]);
                }
                y
            }
        }
    }

    fn ghost_bottleneck(&mut self, x: Shape, c2: usize, k: usize, s: usize) -> Shape {
        let c_ = c2 / 2;
        let mut y = self.ghost(x, c_, 1, 1, 1);
        if s == 2 {
            y = self.conv(y, c_, k, s, k / 2, c_);
        }
        let y = self.ghost(y, c2, 1, 1, 1);
        if s == 2 {
            let z = self.conv(x, x.0, k, s, k / 2, x.0);
            self.conv(z, c2, 1, 1, 0, 1);
        }
        y
    }
}

/// Complexity of `arch` as yolov5's model_info reports it (input 640x640).
pub fn complexity(arch: &Architecture) -> Complexity {
    let mut acc = Acc::default();
    let mut shapes: Vec<Shape> = Vec::new();
    for layer in &arch.layers {
        let inputs: Vec<Shape> = if layer.index == 0 {
            vec![(3, 32, 32)]
        } else {
            layer.from.iter().map(|&f| shapes[f]).collect()
        };
        let out = acc.module(&layer.module, &inputs);
        shapes.push(out);
    }
    acc.state += arch.anchors.iter().map(|a| a.len() as u64).sum::<u64>();
    Complexity {
        params: acc.params,
        params_fused: acc.fused,
        gflops: acc.macs * 2.0 / 1e9 * (640.0 / 32.0) * (640.0 / 32.0),
        state_values: acc.state,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ModelConfig;

    /// Table 4 of the GY-SLAM paper as ../shared/fixtures/detector/README.md reproduces it
    /// with yolov5 and thop: (model, params training, params fused, GFLOPs).
    const TABLE_4: [(&str, u64, u64, f64); 8] = [
        ("yolov5s", 7_027_720, 7_018_216, 15.7737),
        ("ghost", 3_689_936, 3_681_120, 8.0458),
        ("ghost-coord", 3_767_824, 3_759_008, 8.1442),
        ("ghost-carafe", 3_830_040, 3_821_224, 8.3155),
        ("ghost-coord-carafe", 3_907_928, 3_899_112, 8.4139),
        ("ghost-se", 3_722_704, 3_713_888, 8.0728),
        ("ghost-coord-se", 3_800_592, 3_791_776, 8.1712),
        ("gy", 3_940_696, 3_931_880, 8.4409),
    ];

    #[test]
    fn table_4_is_reproduced_exactly() {
        for (name, params, fused, gflops) in TABLE_4 {
            let arch = Architecture::from_config(&ModelConfig::load(name).unwrap(), None).unwrap();
            let c = complexity(&arch);
            assert_eq!(c.params, params, "{name} training parameters");
            assert_eq!(c.params_fused, fused, "{name} fused parameters");
            assert!(
                (c.gflops - gflops).abs() < 5e-5,
                "{name}: {} GFLOPs vs {gflops}",
                c.gflops
            );
        }
    }
}

//! The architecture a model YAML describes, built as yolov5's `parse_model` (v7.0) builds it:
//! repeats scaled by `depth_multiple`, channels by `width_multiple` rounded up to multiples of 8,
//! C3/C3Ghost taking the repeat count, Concat summing channels, Detect taking its inputs'.

use crate::config::{Arg, ModelConfig};
use crate::DetectError;

/// A module with its constructor arguments resolved.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "type")]
pub enum ModuleSpec {
    /// yolov5 `Conv`: conv (no bias) + BatchNorm + SiLU (or no activation).
    Conv {
        c1: usize,
        c2: usize,
        k: usize,
        s: usize,
        p: usize,
        g: usize,
        act: bool,
    },
    /// A plain `nn.Conv2d` (Detect's and CARAFE's), optionally with bias.
    Conv2d {
        c1: usize,
        c2: usize,
        k: usize,
        s: usize,
        p: usize,
        bias: bool,
    },
    GhostConv {
        c1: usize,
        c2: usize,
        k: usize,
        s: usize,
        g: usize,
        act: bool,
    },
    Bottleneck {
        c1: usize,
        c2: usize,
        shortcut: bool,
        g: usize,
        e: f64,
    },
    C3 {
        c1: usize,
        c2: usize,
        n: usize,
        shortcut: bool,
        g: usize,
        e: f64,
    },
    GhostBottleneck {
        c1: usize,
        c2: usize,
        k: usize,
        s: usize,
    },
    C3Ghost {
        c1: usize,
        c2: usize,
        n: usize,
        shortcut: bool,
        g: usize,
        e: f64,
    },
    Sppf {
        c1: usize,
        c2: usize,
        k: usize,
    },
    /// Squeeze-and-excitation: global average pool, Linear(c, c/r), ReLU, Linear(c/r, c), sigmoid.
    Se {
        c: usize,
        reduction: usize,
    },
    /// Two coordinate channels (row, column in [-1, 1]) appended, then a yolov5 Conv.
    CoordConv {
        c1: usize,
        c2: usize,
        k: usize,
        s: usize,
    },
    /// Content-aware reassembly up-sampling (Wang et al. 2019).
    Carafe {
        c: usize,
        scale: usize,
        k_up: usize,
        k_enc: usize,
        c_mid: usize,
    },
    /// `nn.Upsample(scale_factor, 'nearest')`.
    Upsample {
        scale: usize,
    },
    Concat,
    Detect {
        nc: usize,
        na: usize,
        ch: Vec<usize>,
    },
    /// `n > 1` copies of a module that does not take a repeat count.
    Repeat(Vec<ModuleSpec>),
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LayerSpec {
    pub index: usize,
    /// Absolute indices of the inputs (yolov5's -1 resolved).
    pub from: Vec<usize>,
    /// The module name as the YAML writes it.
    pub name: String,
    pub module: ModuleSpec,
    pub c_out: usize,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Architecture {
    pub nc: usize,
    pub anchors: Vec<Vec<f64>>,
    pub layers: Vec<LayerSpec>,
}

fn make_divisible(x: f64, divisor: usize) -> usize {
    ((x / divisor as f64).ceil() as usize) * divisor
}

/// Python's `round` (half to even), as parse_model uses for repeat counts.
fn py_round(x: f64) -> i64 {
    let r = x.round();
    if (x - x.trunc()).abs() == 0.5 && (r as i64) % 2 != 0 {
        (r - x.signum()) as i64
    } else {
        r as i64
    }
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

impl Architecture {
    /// Strides of the head levels: 8, 16, 32 (and 64 for a P6 model), as yolov5's Detect
    /// levels P3, P4, P5(, P6) have them.
    pub fn head_strides(&self) -> Vec<f64> {
        (0..self.anchors.len()).map(|k| 8.0 * 2f64.powi(k as i32)).collect()
    }

    /// The anchors per level in grid units (pixels / stride), as yolov5's Detect buffer and
    /// its loss hold them.
    pub fn grid_anchors(&self) -> Vec<Vec<[f64; 2]>> {
        self.anchors
            .iter()
            .zip(self.head_strides())
            .map(|(a, s)| a.chunks(2).map(|p| [p[0] / s, p[1] / s]).collect())
            .collect()
    }

    /// The anchors as the state dict's `model.N.anchors` holds them: levels x anchors x 2 in
    /// grid units, flattened.
    pub fn anchor_buffer(&self) -> Vec<f32> {
        self.grid_anchors()
            .iter()
            .flatten()
            .flat_map(|p| [p[0] as f32, p[1] as f32])
            .collect()
    }

    /// Take the anchors from a state dict's `model.N.anchors` (grid units, flattened; the
    /// length must be the model's): weights trained with autoanchor carry their own.
    pub fn set_anchor_buffer(&mut self, buffer: &[f32]) {
        let strides = self.head_strides();
        let na = self.anchors.first().map_or(0, |a| a.len() / 2);
        debug_assert_eq!(buffer.len(), strides.len() * na * 2);
        for (k, (level, s)) in self.anchors.iter_mut().zip(strides).enumerate() {
            for (j, v) in level.iter_mut().enumerate() {
                *v = buffer[k * na * 2 + j] as f64 * s;
            }
        }
    }

    /// The state-dict name and shape of Detect's anchor buffer.
    pub fn anchor_buffer_name(&self) -> Option<(String, Vec<usize>)> {
        let det = self.layers.last()?;
        let na = self.anchors.first().map_or(0, |a| a.len() / 2);
        Some((format!("model.{}.anchors", det.index), vec![self.anchors.len(), na, 2]))
    }

    /// Build from a model description; `nc` overrides the YAML's class count.
    pub fn from_config(cfg: &ModelConfig, nc: Option<usize>) -> Result<Architecture, DetectError> {
        let nc = nc.unwrap_or(cfg.nc);
        let na = cfg.anchors[0].len() / 2;
        let no = na * (nc + 5);
        let (gd, gw) = (cfg.depth_multiple, cfg.width_multiple);
        let mut ch: Vec<usize> = Vec::new();
        let mut layers = Vec::new();
        for (i, row) in cfg.layers.iter().enumerate() {
            let err = |m: String| DetectError::Config {
                source_name: cfg.source.clone(),
                message: format!("layer {i} ({}): {m}", row.module),
            };
            let from: Vec<usize> = row
                .from
                .iter()
                .map(|&f| {
                    let abs = if f < 0 { i as i64 + f } else { f };
                    if abs < 0 || abs as usize >= i {
                        Err(err(format!("input {f} does not refer to an earlier layer")))
                    } else {
                        Ok(abs as usize)
                    }
                })
                .collect::<Result<_, _>>()
                .or_else(|e| if i == 0 && row.from == [-1] { Ok(vec![]) } else { Err(e) })?;
            let c_in = |k: usize| -> usize {
                if i == 0 {
                    3
                } else {
                    ch[from[k]]
                }
            };
            let n = if row.number > 1 {
                py_round(row.number as f64 * gd).max(1) as usize
            } else {
                row.number.max(1) as usize
            };
            let int = |k: usize, default: Option<i64>| -> Result<i64, DetectError> {
                match row.args.get(k) {
                    Some(a) => a
                        .as_i64()
                        .ok_or_else(|| err(format!("argument {k} must be an integer, got {a:?}"))),
                    None => default.ok_or_else(|| err(format!("missing argument {k}"))),
                }
            };
            let boolean = |k: usize, default: bool| match row.args.get(k) {
                Some(Arg::Bool(b)) => *b,
                _ => default,
            };
            let width = |c2: i64| {
                if c2 as usize != no {
                    make_divisible(c2 as f64 * gw, 8)
                } else {
                    c2 as usize
                }
            };
            // Modules whose first argument is the output width: c1 from the input, c2 scaled.
            let conv_like = matches!(
                row.module.as_str(),
                "Conv"
                    | "DWConv"
                    | "GhostConv"
                    | "CoordConv"
                    | "Bottleneck"
                    | "GhostBottleneck"
                    | "C3"
                    | "C3Ghost"
                    | "SPPF"
                    | "SE"
            );
            let (c1, c2) = if conv_like {
                (c_in(0), width(int(0, None)?))
            } else {
                (0, 0)
            };
            let (module, c2, repeat_inside) = match row.module.as_str() {
                "Conv" | "DWConv" => {
                    let k = int(1, Some(1))? as usize;
                    let s = int(2, Some(1))? as usize;
                    let p = match row.args.get(3) {
                        Some(Arg::Null) | None => k / 2,
                        Some(a) => a.as_i64().ok_or_else(|| err("padding must be an integer".into()))? as usize,
                    };
                    let g = if row.module == "DWConv" {
                        gcd(c1, c2)
                    } else {
                        int(4, Some(1))? as usize
                    };
                    (
                        ModuleSpec::Conv {
                            c1,
                            c2,
                            k,
                            s,
                            p,
                            g,
                            act: true,
                        },
                        c2,
                        false,
                    )
                }
                "GhostConv" => {
                    let m = ModuleSpec::GhostConv {
                        c1,
                        c2,
                        k: int(1, Some(1))? as usize,
                        s: int(2, Some(1))? as usize,
                        g: int(3, Some(1))? as usize,
                        act: true,
                    };
                    (m, c2, false)
                }
                "CoordConv" => (
                    ModuleSpec::CoordConv {
                        c1,
                        c2,
                        k: int(1, Some(1))? as usize,
                        s: int(2, Some(1))? as usize,
                    },
                    c2,
                    false,
                ),
                "Bottleneck" => (
                    ModuleSpec::Bottleneck {
                        c1,
                        c2,
                        shortcut: boolean(1, true),
                        g: int(2, Some(1))? as usize,
                        e: 0.5,
                    },
                    c2,
                    false,
                ),
                "GhostBottleneck" => (
                    ModuleSpec::GhostBottleneck {
                        c1,
                        c2,
                        k: int(1, Some(3))? as usize,
                        s: int(2, Some(1))? as usize,
                    },
                    c2,
                    false,
                ),
                "C3" | "C3Ghost" => {
                    let shortcut = boolean(1, true);
                    let m = if row.module == "C3" {
                        ModuleSpec::C3 {
                            c1,
                            c2,
                            n,
                            shortcut,
                            g: 1,
                            e: 0.5,
                        }
                    } else {
                        ModuleSpec::C3Ghost {
                            c1,
                            c2,
                            n,
                            shortcut,
                            g: 1,
                            e: 0.5,
                        }
                    };
                    (m, c2, true)
                }
                "SPPF" => (
                    ModuleSpec::Sppf {
                        c1,
                        c2,
                        k: int(1, Some(5))? as usize,
                    },
                    c2,
                    false,
                ),
                "SE" => {
                    if c1 != c2 {
                        return Err(err(format!("SE keeps its channels: input {c1}, requested {c2}")));
                    }
                    let r = int(1, Some(16))? as usize;
                    if r == 0 || c1 % r != 0 {
                        return Err(err(format!("reduction {r} must divide the {c1} channels")));
                    }
                    (ModuleSpec::Se { c: c1, reduction: r }, c1, false)
                }
                "CARAFE" => {
                    let c = c_in(0);
                    let m = ModuleSpec::Carafe {
                        c,
                        scale: int(0, Some(2))? as usize,
                        k_up: int(1, Some(5))? as usize,
                        k_enc: int(2, Some(3))? as usize,
                        c_mid: int(3, Some(64))? as usize,
                    };
                    (m, c, false)
                }
                "nn.Upsample" | "Upsample" => {
                    let scale = int(1, Some(2))? as usize;
                    (ModuleSpec::Upsample { scale }, c_in(0), false)
                }
                "Concat" => {
                    let c = (0..from.len()).map(c_in).sum();
                    (ModuleSpec::Concat, c, false)
                }
                "Detect" => {
                    let chs: Vec<usize> = (0..from.len()).map(c_in).collect();
                    if chs.len() != cfg.anchors.len() {
                        return Err(err(format!(
                            "{} inputs but {} anchor levels",
                            chs.len(),
                            cfg.anchors.len()
                        )));
                    }
                    (ModuleSpec::Detect { nc, na, ch: chs }, no, false)
                }
                other => return Err(err(format!("unknown module `{other}`"))),
            };
            let module = if n > 1 && !repeat_inside {
                ModuleSpec::Repeat(vec![module; n])
            } else {
                module
            };
            if i == 0 {
                ch.clear();
            }
            ch.push(c2);
            layers.push(LayerSpec {
                index: i,
                from: if i == 0 { vec![] } else { from },
                name: row.module.clone(),
                module,
                c_out: c2,
            });
        }
        Ok(Architecture {
            nc,
            anchors: cfg.anchors.clone(),
            layers,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yolov5s_channels_follow_parse_model() {
        let a = Architecture::from_config(&ModelConfig::load("yolov5s").unwrap(), None).unwrap();
        let c: Vec<usize> = a.layers.iter().map(|l| l.c_out).collect();
        assert_eq!(
            c,
            vec![
                32, 64, 64, 128, 128, 256, 256, 512, 512, 512, 256, 256, 512, 256, 128, 128, 256, 128, 128, 256, 256,
                256, 512, 512, 24
            ]
        );
        assert_eq!(
            a.layers[4].module,
            ModuleSpec::C3 {
                c1: 128,
                c2: 128,
                n: 2,
                shortcut: true,
                g: 1,
                e: 0.5
            }
        );
        assert_eq!(
            a.layers[24].module,
            ModuleSpec::Detect {
                nc: 3,
                na: 3,
                ch: vec![128, 256, 512]
            }
        );
        let a80 = Architecture::from_config(&ModelConfig::load("yolov5s").unwrap(), Some(80)).unwrap();
        assert_eq!(a80.layers[24].c_out, 255);
    }

    #[test]
    fn py_round_is_half_to_even() {
        assert_eq!(
            (py_round(0.5), py_round(1.5), py_round(2.5), py_round(2.97)),
            (0, 2, 2, 3)
        );
    }
}

//! Weights in safetensors files with PyTorch state-dict names (`model.N.conv.weight`,
//! `model.N.bn.running_var`, ..., `model.N.anchors`), as a plain `state_dict` saved by
//! `safetensors.torch.save_file` holds them. f32, f16 and bf16 tensors are read.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use safetensors::{Dtype, SafeTensors};
use std::collections::BTreeMap;
use std::path::Path;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum WeightsError {
    #[error("{}: {message}", path.display())]
    File { path: std::path::PathBuf, message: String },
    #[error("weights do not fit the model: {0}")]
    Mismatch(String),
}

/// Where a network's parameters come from: a weights file, or seeded random values (for
/// benchmarks and shape checks).
pub trait ParamSource {
    /// The values of the tensor `name`, which must have `shape`.
    fn tensor(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>, WeightsError>;

    /// The BatchNorm epsilon the weights were trained with, if they say.
    fn bn_eps(&self) -> Option<f32> {
        None
    }

    /// Detect's anchor buffer `name` (grid units) if the weights hold one of `shape`: weights
    /// trained with autoanchor decode with their own anchors, not the YAML's.
    fn anchors(&self, _name: &str, _shape: &[usize]) -> Option<Vec<f32>> {
        None
    }
}

impl ParamSource for Weights {
    fn tensor(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>, WeightsError> {
        self.get(name, shape).map(|v| v.to_vec())
    }

    fn anchors(&self, name: &str, shape: &[usize]) -> Option<Vec<f32>> {
        self.tensor(name, shape).ok()
    }

    fn bn_eps(&self) -> Option<f32> {
        self.metadata.get("bn_eps").and_then(|v| v.parse().ok())
    }
}

/// PyTorch-like random initialisation from a seed and the tensor's name: weights uniform in
/// +-1/sqrt(fan_in), BatchNorm at identity (weight 1, bias 0, mean 0, var 1).
pub struct RandomParams {
    pub seed: u64,
}

impl ParamSource for RandomParams {
    fn tensor(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>, WeightsError> {
        let n: usize = shape.iter().product();
        let fill = |v: f32| Ok(vec![v; n]);
        if name.ends_with("bn.weight") || name.ends_with("running_var") {
            return fill(1.0);
        }
        if name.ends_with("bn.bias") || name.ends_with("running_mean") {
            return fill(0.0);
        }
        let fan_in: usize = shape.iter().skip(1).product::<usize>().max(1);
        let bound = 1.0 / (fan_in as f32).sqrt();
        // One stream per tensor, seeded by the seed and the tensor's name (FNV-1a): a tensor's
        // values do not depend on the order the network asks for them.
        let stream = name.bytes().fold(self.seed ^ 0xCBF2_9CE4_8422_2325, |h, b| {
            (h ^ b as u64).wrapping_mul(0x100_0000_01B3)
        });
        let mut rng = ChaCha8Rng::seed_from_u64(stream);
        Ok((0..n).map(|_| rng.gen_range(-bound..bound)).collect())
    }
}

/// Named tensors (shape, values as f32).
#[derive(Debug, Clone, Default)]
pub struct Weights {
    pub tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    /// The file's `__metadata__` (e.g. `bn_eps`).
    pub metadata: BTreeMap<String, String>,
}

fn f16_to_f32(bits: u16) -> f32 {
    let sign = ((bits >> 15) as u32) << 31;
    let exp = ((bits >> 10) & 0x1f) as u32;
    let frac = (bits & 0x3ff) as u32;
    let v = match exp {
        0 if frac == 0 => sign,
        0 => {
            // Subnormal: normalise.
            let mut e = 127 - 15 + 1;
            let mut f = frac;
            while f & 0x400 == 0 {
                f <<= 1;
                e -= 1;
            }
            sign | ((e as u32) << 23) | ((f & 0x3ff) << 13)
        }
        0x1f => sign | 0x7f80_0000 | (frac << 13),
        _ => sign | ((exp + 127 - 15) << 23) | (frac << 13),
    };
    f32::from_bits(v)
}

/// f32 to IEEE half, rounding to nearest even (overflow to infinity, small values to
/// subnormals or zero).
fn f32_to_f16(v: f32) -> u16 {
    let bits = v.to_bits();
    let sign = ((bits >> 16) & 0x8000) as u16;
    let exp = ((bits >> 23) & 0xff) as i32;
    let frac = bits & 0x7f_ffff;
    if exp == 0xff {
        return sign | 0x7c00 | if frac != 0 { 0x200 } else { 0 };
    }
    let e = exp - 127 + 15;
    if e >= 0x1f {
        return sign | 0x7c00;
    }
    if e <= 0 {
        if e < -10 {
            return sign;
        }
        let m = frac | 0x80_0000;
        let shift = (14 - e) as u32;
        let half = m >> shift;
        let rem = m & ((1 << shift) - 1);
        let mid = 1 << (shift - 1);
        let round = (rem > mid || (rem == mid && half & 1 == 1)) as u32;
        return sign | (half + round) as u16;
    }
    let half = ((e as u32) << 10) | (frac >> 13);
    let rem = frac & 0x1fff;
    let round = (rem > 0x1000 || (rem == 0x1000 && half & 1 == 1)) as u32;
    sign | (half + round) as u16
}

impl Weights {
    pub fn load(path: &Path) -> Result<Weights, WeightsError> {
        let file_err = |message: String| WeightsError::File {
            path: path.to_path_buf(),
            message,
        };
        let bytes = std::fs::read(path).map_err(|e| file_err(e.to_string()))?;
        Weights::from_bytes(&bytes).map_err(file_err)
    }

    /// Parse a safetensors file's bytes; `Err` says what is wrong with them.
    pub fn from_bytes(bytes: &[u8]) -> Result<Weights, String> {
        let st = SafeTensors::deserialize(bytes).map_err(|e| format!("not a safetensors file: {e}"))?;
        let metadata = SafeTensors::read_metadata(bytes)
            .ok()
            .and_then(|(_, m)| m.metadata().clone())
            .map(|m| m.into_iter().collect())
            .unwrap_or_default();
        let mut tensors = BTreeMap::new();
        for (name, view) in st.tensors() {
            let data = view.data();
            let values: Vec<f32> = match view.dtype() {
                Dtype::F32 => data
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect(),
                Dtype::F16 => data
                    .chunks_exact(2)
                    .map(|b| f16_to_f32(u16::from_le_bytes([b[0], b[1]])))
                    .collect(),
                Dtype::BF16 => data
                    .chunks_exact(2)
                    .map(|b| f32::from_bits((u16::from_le_bytes([b[0], b[1]]) as u32) << 16))
                    .collect(),
                Dtype::F64 => data
                    .chunks_exact(8)
                    .map(|b| f64::from_le_bytes(b.try_into().unwrap()) as f32)
                    .collect(),
                other => return Err(format!("tensor `{name}` has unsupported dtype {other:?}")),
            };
            tensors.insert(name, (view.shape().to_vec(), values));
        }
        Ok(Weights { tensors, metadata })
    }

    /// Write f32 tensors (e.g. head outputs) to a safetensors file.
    pub fn save(path: &Path, tensors: &[(&str, Vec<usize>, &[f32])]) -> Result<(), WeightsError> {
        let w = Weights {
            tensors: tensors
                .iter()
                .map(|(n, s, v)| (n.to_string(), (s.clone(), v.to_vec())))
                .collect(),
            metadata: BTreeMap::new(),
        };
        w.save_all(path)
    }

    /// Write every tensor (f32) and the metadata: the project's own checkpoint format, the same
    /// PyTorch state-dict names, readable by `safetensors.torch.load_file`.
    pub fn save_all(&self, path: &Path) -> Result<(), WeightsError> {
        self.save_as(path, false)
    }

    /// Write every tensor as f32, or as f16 when `half` (half the size; about 3 significant
    /// digits, enough for inference — `load` converts back exactly).
    pub fn save_as(&self, path: &Path, half: bool) -> Result<(), WeightsError> {
        let dtype = if half { Dtype::F16 } else { Dtype::F32 };
        let bytes: Vec<(&String, &Vec<usize>, Vec<u8>)> = self
            .tensors
            .iter()
            .map(|(n, (s, v))| {
                let raw = if half {
                    v.iter().flat_map(|x| f32_to_f16(*x).to_le_bytes()).collect()
                } else {
                    v.iter().flat_map(|x| x.to_le_bytes()).collect()
                };
                (n, s, raw)
            })
            .collect();
        let views = bytes
            .iter()
            .map(|(n, s, b)| {
                Ok((
                    (*n).clone(),
                    safetensors::tensor::TensorView::new(dtype, (*s).clone(), b)
                        .map_err(|e| WeightsError::Mismatch(e.to_string()))?,
                ))
            })
            .collect::<Result<Vec<_>, WeightsError>>()?;
        let meta: std::collections::HashMap<String, String> = self.metadata.clone().into_iter().collect();
        safetensors::serialize_to_file(views, (!meta.is_empty()).then_some(meta), path).map_err(|e| {
            WeightsError::File {
                path: path.to_path_buf(),
                message: e.to_string(),
            }
        })
    }

    /// The tensor `name` with exactly `shape`.
    pub fn get(&self, name: &str, shape: &[usize]) -> Result<&[f32], WeightsError> {
        match self.tensors.get(name) {
            None => Err(WeightsError::Mismatch(format!(
                "missing `{name}` (expected shape {shape:?})"
            ))),
            Some((s, _)) if s != shape => Err(WeightsError::Mismatch(format!(
                "`{name}` has shape {s:?}, the model needs {shape:?}"
            ))),
            Some((_, v)) => Ok(v),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checkpoints_round_trip() {
        let dir = std::env::temp_dir().join(format!("gy-detect-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("w.safetensors");
        let mut w = Weights::default();
        w.tensors
            .insert("model.0.conv.weight".into(), (vec![2, 1, 1, 1], vec![1.5, -2.25]));
        w.tensors
            .insert("model.24.anchors".into(), (vec![1, 1, 2], vec![10.0, 13.0]));
        w.metadata.insert("bn_eps".into(), "0.001".into());
        w.save_all(&path).unwrap();
        let back = Weights::load(&path).unwrap();
        assert_eq!(back.tensors, w.tensors);
        assert_eq!(back.metadata, w.metadata);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn half_precision_round_trips() {
        for v in [1.0f32, -2.0, 0.333_251_95, 5.960_464_5e-8, 65504.0, 0.0, -7.25] {
            assert_eq!(f16_to_f32(f32_to_f16(v)), v, "{v}");
        }
        for v in [0.1f32, 2.5e-2, -1e-5, 123.456, 1e-3] {
            let back = f16_to_f32(f32_to_f16(v));
            assert!((back - v).abs() <= v.abs() * 1e-3 + 6e-8, "{v} -> {back}");
        }
        assert_eq!(f16_to_f32(f32_to_f16(1e6)), f32::INFINITY);
    }

    #[test]
    fn half_precision_converts_exactly() {
        for (bits, v) in [
            (0x3C00u16, 1.0f32),
            (0xC000, -2.0),
            (0x3555, 0.333_251_95),
            (0x0001, 5.960_464_5e-8),
            (0x7BFF, 65504.0),
            (0x0000, 0.0),
        ] {
            assert_eq!(f16_to_f32(bits), v, "{bits:#x}");
        }
    }
}

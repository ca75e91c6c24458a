//! The trainable state of a network under PyTorch's state-dict names: parameters (with their
//! gradients and optimiser group) and buffers (BatchNorm running statistics, Detect anchors).
//! The same names the inference [`Network`](crate::nn::Network) loads, so a checkpoint saved
//! here is a weights file there.

use crate::nn::{ParamSource, Weights, WeightsError};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// yolov5's optimiser groups (`smart_optimizer`): weights decay, BatchNorm weights and biases
/// do not.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Group {
    Weight,
    BnWeight,
    Bias,
}

#[derive(Debug, Clone)]
pub struct Param {
    pub name: String,
    pub shape: Vec<usize>,
    pub value: Vec<f32>,
    pub grad: Vec<f32>,
    pub group: Group,
}

#[derive(Debug, Clone)]
pub struct Buffer {
    pub name: String,
    pub shape: Vec<usize>,
    pub value: Vec<f32>,
}

/// Index of a parameter in a [`ParamStore`].
pub type Pid = usize;
/// Index of a buffer in a [`ParamStore`].
pub type Bid = usize;

#[derive(Debug, Clone, Default)]
pub struct ParamStore {
    pub params: Vec<Param>,
    pub buffers: Vec<Buffer>,
    param_index: HashMap<String, Pid>,
    buffer_index: HashMap<String, Bid>,
}

impl ParamStore {
    pub fn add_param(&mut self, name: String, shape: Vec<usize>, value: Vec<f32>, group: Group) -> Pid {
        debug_assert_eq!(value.len(), shape.iter().product::<usize>());
        let id = self.params.len();
        self.param_index.insert(name.clone(), id);
        self.params.push(Param {
            grad: vec![0.0; value.len()],
            name,
            shape,
            value,
            group,
        });
        id
    }

    pub fn add_buffer(&mut self, name: String, shape: Vec<usize>, value: Vec<f32>) -> Bid {
        let id = self.buffers.len();
        self.buffer_index.insert(name.clone(), id);
        self.buffers.push(Buffer { name, shape, value });
        id
    }

    pub fn param(&self, name: &str) -> Option<Pid> {
        self.param_index.get(name).copied()
    }

    pub fn buffer(&self, name: &str) -> Option<Bid> {
        self.buffer_index.get(name).copied()
    }

    pub fn zero_grad(&mut self) {
        for p in &mut self.params {
            p.grad.fill(0.0);
        }
    }

    /// Every tensor, parameters then buffers, for saving.
    pub fn tensors(&self) -> Vec<(&str, Vec<usize>, &[f32])> {
        let params = self
            .params
            .iter()
            .map(|p| (p.name.as_str(), p.shape.clone(), p.value.as_slice()));
        let buffers = self
            .buffers
            .iter()
            .map(|b| (b.name.as_str(), b.shape.clone(), b.value.as_slice()));
        params.chain(buffers).collect()
    }

    /// Every value, parameters then buffers, as one flat list (EMA, resume).
    pub fn values_mut(&mut self) -> impl Iterator<Item = &mut Vec<f32>> {
        self.params
            .iter_mut()
            .map(|p| &mut p.value)
            .chain(self.buffers.iter_mut().map(|b| &mut b.value))
    }

    pub fn values(&self) -> impl Iterator<Item = &Vec<f32>> {
        self.params
            .iter()
            .map(|p| &p.value)
            .chain(self.buffers.iter().map(|b| &b.value))
    }

    /// yolov5's `intersect_dicts`: copy in the tensors of `w` whose names and shapes fit (e.g.
    /// all but the Detect convolutions of weights trained for another class count). Returns
    /// (tensors copied, tensors in this store); names `wanted` rejects are left alone.
    pub fn load_matching(&mut self, w: &Weights, wanted: impl Fn(&str) -> bool) -> (usize, usize) {
        let mut copied = 0;
        let total = self.params.len() + self.buffers.len();
        let mut take = |name: &str, shape: &[usize], dst: &mut Vec<f32>| {
            if !wanted(name) {
                return;
            }
            if let Ok(v) = w.get(name, shape) {
                dst.copy_from_slice(v);
                copied += 1;
            }
        };
        for p in &mut self.params {
            take(&p.name, &p.shape, &mut p.value);
        }
        for b in &mut self.buffers {
            take(&b.name, &b.shape, &mut b.value);
        }
        (copied, total)
    }

    pub fn save(&self, path: &Path, metadata: &BTreeMap<String, String>) -> Result<(), WeightsError> {
        let w = Weights {
            tensors: self
                .tensors()
                .into_iter()
                .map(|(n, s, v)| (n.to_string(), (s, v.to_vec())))
                .collect(),
            metadata: metadata.clone(),
        };
        w.save_all(path)
    }
}

impl ParamSource for ParamStore {
    fn tensor(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>, WeightsError> {
        let (have, value) = if let Some(&i) = self.param_index.get(name) {
            (&self.params[i].shape, &self.params[i].value)
        } else if let Some(&i) = self.buffer_index.get(name) {
            (&self.buffers[i].shape, &self.buffers[i].value)
        } else {
            return Err(WeightsError::Mismatch(format!("no tensor {name}")));
        };
        if have != shape {
            return Err(WeightsError::Mismatch(format!(
                "{name} is {have:?}, the model needs {shape:?}"
            )));
        }
        Ok(value.clone())
    }

    fn bn_eps(&self) -> Option<f32> {
        Some(crate::nn::net::BN_EPS)
    }

    fn anchors(&self, name: &str, shape: &[usize]) -> Option<Vec<f32>> {
        self.tensor(name, shape).ok()
    }
}

//! Inference kernels and the network forward pass: CHW f32 tensors, convolutions with folded
//! BatchNorm (GEMM through `matrixmultiply` for dense ones, direct loops for depthwise ones),
//! and the YOLOv5/GY modules on top.

pub mod net;
pub mod ops;
pub mod tensor;
pub mod weights;

pub use net::Network;
pub use tensor::Tensor;
pub use weights::{ParamSource, RandomParams, Weights, WeightsError};

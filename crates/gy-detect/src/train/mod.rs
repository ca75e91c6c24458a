//! Training of the YOLOv5-family models: a tape of the modules' operations with hand-written
//! gradients ([`graph`], [`conv_grad`]), the trainable model under yolov5's state-dict names
//! ([`model`], [`params`]), the loss with its gradient ([`loss_grad`]), and yolov5's recipe
//! around them: datasets ([`data`]), AutoAnchor ([`autoanchor`]), augmentation ([`augment`]), SGD, schedule and EMA
//! ([`optim`]), validation ([`val`]) and the epoch loop with checkpoints ([`trainer`]).

pub mod augment;
pub mod autoanchor;
pub mod carafe_grad;
#[cfg(any(test, feature = "cuda"))]
mod conv_gpu;
pub mod conv_grad;
pub mod data;
pub mod graph;
pub mod hyp;
mod kernels;
pub mod loss_grad;
pub mod model;
pub mod optim;
pub mod params;
pub mod trainer;
pub mod val;
mod weight_grad;

pub use graph::{Batch, Graph};
pub use model::{HeadOutput, TrainModel};
pub use params::{Group, Param, ParamStore};
pub use trainer::{Monitor, TrainConfig, TrainError, Trainer};

#[cfg(test)]
mod grad_check;

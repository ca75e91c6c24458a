//! Training of the YOLOv5-family models: a tape of the modules' operations with hand-written
//! gradients ([`graph`], [`conv_grad`]), the trainable model under yolov5's state-dict names
//! ([`model`], [`params`]), and the loss with its gradient ([`loss_grad`]).

pub mod conv_grad;
pub mod graph;
pub mod loss_grad;
pub mod model;
pub mod params;

pub use graph::{Batch, Graph};
pub use model::{HeadOutput, TrainModel};
pub use params::{Group, Param, ParamStore};

#[cfg(test)]
mod grad_check;

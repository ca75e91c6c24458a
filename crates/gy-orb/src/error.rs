use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum OrbError {
    #[error("image is empty (0x0)")]
    Empty,
    #[error("image {width}x{height} is too small for {levels} pyramid levels at scale factor {scale}: the top level would be {top_w}x{top_h}, at least {min}x{min} is needed")]
    TooSmall {
        width: usize,
        height: usize,
        levels: usize,
        scale: f32,
        top_w: usize,
        top_h: usize,
        min: usize,
    },
    #[error("{0}-bit images are not supported for features (a depth map?); give an 8-bit grey or colour image")]
    UnsupportedDepth(u32),
    #[error("mask is {mask_w}x{mask_h} but the image is {width}x{height}")]
    MaskSize {
        mask_w: usize,
        mask_h: usize,
        width: usize,
        height: usize,
    },
    #[error("invalid ORB parameters: {0}")]
    InvalidParams(String),
}

//! Exit codes: 2 for bad input (unreadable or malformed files, impossible options, data that
//! cannot be evaluated), 1 for everything else (e.g. an output that cannot be written). clap
//! itself exits with 2 on usage errors.

use gy_dense::DenseError;
use gy_eval::EvalError;
use gy_io::IoError;

pub const BAD_INPUT: i32 = 2;
pub const FAILURE: i32 = 1;

/// Marks an error as caused by the user's input.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

pub fn code_for(err: &anyhow::Error) -> i32 {
    for cause in err.chain() {
        if let Some(io) = cause.downcast_ref::<IoError>() {
            return match io {
                IoError::Write { .. } => FAILURE,
                _ => BAD_INPUT,
            };
        }
        if let Some(dense) = cause.downcast_ref::<DenseError>() {
            return match dense {
                DenseError::Write { .. } => FAILURE,
                _ => BAD_INPUT,
            };
        }
        if cause.downcast_ref::<EvalError>().is_some() || cause.downcast_ref::<BadInput>().is_some() {
            return BAD_INPUT;
        }
    }
    FAILURE
}

pub mod demo;
pub mod eval;

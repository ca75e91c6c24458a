pub mod bench;
pub mod demo;
pub mod detect;
pub mod eval;
pub mod orb;
pub mod sim;

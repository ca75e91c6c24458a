pub mod bench;
pub mod demo;
pub mod eval;
pub mod orb;
pub mod sim;

pub mod bench;
pub mod demo;
pub mod detect;
pub mod detect_run;
pub mod eval;
pub mod orb;
pub mod sim;

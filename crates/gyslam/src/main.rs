//! `gyslam`: the command-line front end. Thin by design: argument parsing, wiring and reports;
//! the work happens in the library crates.

mod cli;
mod commands;
mod exit;

use clap::Parser;

/// Let a closed pipe end the process quietly (`gyslam ... | head`), as Unix tools do, instead
/// of `println!` panicking on the broken pipe: Rust ignores SIGPIPE by default.
#[cfg(unix)]
fn default_sigpipe() {
    // SAFETY: restoring the default disposition of one signal before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() {
    #[cfg(unix)]
    default_sigpipe();
    let cli = cli::Cli::parse();
    let result = match cli.command {
        cli::Command::Eval { metric } => commands::eval::run(metric),
        cli::Command::Demo(args) => commands::demo::run(args),
        cli::Command::Orb { command } => commands::orb::run(command),
        cli::Command::Run(args) => commands::run::run(args),
        cli::Command::Train(args) => commands::train::run(args),
        cli::Command::Val(args) => commands::val::run(args),
        cli::Command::Cloud { command } => commands::cloud::run(command),
        cli::Command::Bench { command } => commands::bench::run(command),
        cli::Command::Sim(args) => commands::sim::run(args),
        cli::Command::Detect(args) => commands::detect::run(args),
    };
    if let Err(err) = result {
        eprintln!("error: {}", one_line(&err));
        std::process::exit(exit::code_for(&err));
    }
}

/// The cause chain on one line, joined by ": ", without repeating a cause that an outer
/// message already quotes (some errors print their source in their own message).
fn one_line(err: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in err.chain() {
        let text = cause.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line.replace('\n', " ")
}

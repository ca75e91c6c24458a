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

/// Keep freed memory in the process. glibc hands every freed block above its mmap threshold
/// (128 KiB at first) back to the kernel and maps fresh pages, zeroed by the kernel on first
/// touch, for the next: the detector's activations, allocated and freed every frame, cost ~1,300
/// page faults (5 MB of zeroing) per 320x256 detection, and a training step ~50,000. With the
/// threshold at glibc's maximum (32 MiB) and trimming only above 256 MiB free, those blocks are
/// reused from the heap (the process keeps its peak size, which it reaches every frame anyway).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn keep_freed_memory() {
    // SAFETY: mallopt only sets allocator parameters; called before any thread starts.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 256 << 20);
    }
}

fn main() {
    #[cfg(unix)]
    default_sigpipe();
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    keep_freed_memory();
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

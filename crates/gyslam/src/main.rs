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

/// The allocator: mimalloc, told never to return freed memory to the kernel. With glibc's
/// malloc every freed block above its mmap threshold went back to the kernel, and the next one
/// came as fresh pages, zeroed by the kernel on first touch: a training step (GY, batch 16 at
/// 320) took ~170,000 page faults, ~8% of its CPU, because glibc caps the threshold at 32 MiB
/// and a batch's activations are larger; the detector's per-frame tensors ~1,300 per frame
/// before the threshold was raised. mimalloc keeps them, as long as it does not purge freed
/// pages (by default it does a second after they are freed: a step still took ~17,000 faults).
/// The process keeps its peak size, which it reaches every frame or step anyway.
/// docs/BENCHMARKS.md has the figures.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// `mi_option_purge_delay` in mimalloc.h's `mi_option_e` (v2 and v3; the crate builds v3);
/// the Rust bindings do not name it. `purge_delay_is_option_15` checks the index against the
/// option's default.
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

fn keep_freed_memory() {
    // SAFETY: mi_option_set only sets an allocator parameter (-1: never purge).
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) }
}

fn main() {
    #[cfg(unix)]
    default_sigpipe();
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The index of `mi_option_purge_delay` (the bindings do not name it): v3's default for it
    /// (1000 ms, src/options.c; its neighbours' are 1 and 0), then the setting takes.
    #[test]
    fn purge_delay_is_option_15() {
        // SAFETY: reading and setting allocator parameters.
        unsafe {
            if std::env::var_os("MIMALLOC_PURGE_DELAY").is_none() {
                assert_eq!(libmimalloc_sys::mi_option_get(MI_OPTION_PURGE_DELAY), 1000);
            }
            keep_freed_memory();
            assert_eq!(libmimalloc_sys::mi_option_get(MI_OPTION_PURGE_DELAY), -1);
        }
    }
}

//! `nearmiss`: a thin command-line layer over the nearmiss libraries. It parses flags, calls
//! the libraries and prints; the logic lives in the crates.

mod bounds;
mod commands;
mod error;
mod output;
mod progress;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Learn to drive safely and efficiently in near-accident scenarios (H-ReIL).
#[derive(Parser)]
#[command(name = "nearmiss", version, about, long_about = None, propagate_version = true)]
struct Cli {
    /// Replace read-only output files (devices, FIFOs and directories are never replaced).
    #[arg(long, global = true)]
    force: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate one 4 m × 2 m car under a control sequence and print its states as CSV.
    Replay(commands::replay::Args),
    /// Draw a world to PNG, SVG or an animated GIF.
    Render(commands::render::Args),
    /// List, show and check the scenarios.
    Scenarios(commands::scenarios::Args),
    /// Run episodes of a scenario under a policy and summarise them.
    Run(commands::run::Args),
    /// Collect expert demonstrations of one mode to Parquet (with a JSON sidecar).
    Collect(commands::collect::Args),
    /// Train the low-level imitation networks (branched CoIL, or the plain IL baseline).
    TrainIl(commands::train_il::Args),
    /// Train the H-ReIL high-level policy (which mode drives) with PPO.
    #[command(visible_alias = "train-hl")]
    TrainHighLevel(commands::train_high_level::Args),
    /// Evaluate H-ReIL, IL, each mode and random switching on the same episodes.
    Eval(commands::eval::Args),
    /// Run the paper's whole study: collect → train-il → train-high-level → eval → figures → report.
    Reproduce(commands::reproduce::Args),
    /// The multi-seed summary of finished studies (as `reproduce --seeds` writes it).
    Summarize(commands::summarize::Args),
    /// Estimate how rare a policy's failures are (cross-entropy search + importance sampling).
    Stress(commands::stress::Args),
    /// The local web app: drive scenarios by hand, replay recorded episodes, run the user study.
    Serve(commands::serve::Args),
    /// The paper's user study: make a survey from a run, analyse its answers.
    #[command(subcommand)]
    Survey(commands::survey::Survey),
    /// Measure throughput.
    #[command(subcommand)]
    Bench(commands::bench::Bench),
}

fn main() -> ExitCode {
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to the default at start-up, before any thread
    // exists, has no preconditions.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    nearmiss_output::set_force(cli.force);
    if let Err(e) = nearmiss_output::clean_up_on_signals() {
        eprintln!("warning: temporary files will not be removed on Ctrl-C: {e}");
    }
    error::quiet_panics();
    let result = error::catch_panics(|| match cli.command {
        Command::Replay(args) => commands::replay::run(args),
        Command::Render(args) => commands::render::run(args),
        Command::Scenarios(args) => commands::scenarios::run(args),
        Command::Run(args) => commands::run::run(args),
        Command::Collect(args) => commands::collect::run(args),
        Command::TrainIl(args) => commands::train_il::run(args),
        Command::TrainHighLevel(args) => commands::train_high_level::run(args),
        Command::Eval(args) => commands::eval::run(args),
        Command::Reproduce(args) => commands::reproduce::run(args),
        Command::Summarize(args) => commands::summarize::run(args),
        Command::Stress(args) => commands::stress::run(args),
        Command::Serve(args) => commands::serve::run(args),
        Command::Survey(cmd) => commands::survey::run(cmd),
        Command::Bench(b) => commands::bench::run(b),
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => error::report(&e),
    }
}

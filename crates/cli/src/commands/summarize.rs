//! `nearmiss summarize`: the multi-seed summary of finished studies — the same `summary.md` and
//! `summary.json` as `nearmiss reproduce --seeds` — from their `results.json` files, e.g. of
//! one study per (seed, scenario) run as separate tasks by `python -m nearmiss.sweep`.

use crate::commands::reproduce::print_summary;
use crate::user_bail;
use anyhow::Result;
use nearmiss_study::many::{merge_records, write_summary, StudyRecord};
use std::path::PathBuf;

/// Flags of `nearmiss summarize`.
#[derive(clap::Args)]
#[command(
    after_help = "Each STUDY is a study's results.json or its directory (OUT of `nearmiss reproduce`). Studies at the same master seed are joined (each must hold other scenarios); all must come from the same preset and flags. The seeds are listed in ascending order.\n\nExamples:\n  nearmiss summarize --out runs/sweep runs/sweep/seed-*/*/\n  nearmiss summarize --out runs/both runs/quick-a runs/quick-b"
)]
pub struct Args {
    /// Finished studies: results.json files or the directories holding them.
    #[arg(required = true, value_name = "STUDY")]
    studies: Vec<PathBuf>,
    /// Where summary.md and summary.json go (created if missing).
    #[arg(long)]
    out: PathBuf,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let mut parts = Vec::new();
    for given in &args.studies {
        let path = if given.is_dir() {
            given.join("results.json")
        } else {
            given.clone()
        };
        if !path.is_file() {
            user_bail!(
                "{}: no results.json (a study that has not finished, or not a study)",
                given.display()
            );
        }
        let record = StudyRecord::load(&path)?;
        parts.push((path, record));
    }
    let records = merge_records(parts)?;
    std::fs::create_dir_all(&args.out)
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.out.display()))?;
    let config = &records[0].config;
    let summary = write_summary(&args.out, config, &records)?;
    let seconds: f64 = summary.seconds.iter().sum();
    print_summary(config, &summary, seconds);
    println!("  wrote {}", args.out.join("summary.md").display());
    println!("  wrote {}", args.out.join("summary.json").display());
    Ok(())
}

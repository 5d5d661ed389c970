//! `nearmiss reproduce`: the paper's whole study in one command.

use crate::user_bail;
use anyhow::Result;
use nearmiss_hreil::study::{run_study, StudyConfig, StudyEvent, PAPER_SCENARIOS};
use std::path::PathBuf;

/// Flags of `nearmiss reproduce`.
#[derive(clap::Args)]
#[command(
    after_help = "For every scenario: collect demonstrations of each mode → train the branched CoIL network and the plain IL baseline → train the H-ReIL switcher with PPO → evaluate hreil, il, aggressive, timid and random on the same episodes → draw the figures. Writes OUT/report.md, OUT/results.json, OUT/config.json and one directory per scenario (data/, models/, eval/, figures/).\n\nPresets: --quick (the default; 2,000 demonstrations per mode, short training: minutes) and --full (the paper's 80,000 demonstrations per mode).\n\nExamples:\n  nearmiss reproduce --quick --out runs/quick\n  nearmiss reproduce --full --out runs/full --seed 3\n  nearmiss reproduce --quick --scenarios halting-car,merge --out runs/two\n  nearmiss reproduce --full --out runs/full --resume     # continue an interrupted study"
)]
pub struct Args {
    /// The quick preset (default).
    #[arg(long, conflicts_with = "full")]
    quick: bool,
    /// The full preset: paper-scale data.
    #[arg(long)]
    full: bool,
    /// Output directory (must be new or empty, unless --resume).
    #[arg(long, default_value = "runs/reproduce")]
    out: PathBuf,
    /// Master seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Scenarios, comma-separated (built-in names or files; default: the paper's five).
    #[arg(long, value_delimiter = ',')]
    scenarios: Option<Vec<String>>,
    /// Continue a study in OUT made with the same flags, keeping finished stages.
    #[arg(long)]
    resume: bool,
    /// Override the preset's demonstration episodes per mode.
    #[arg(long)]
    demonstrations: Option<u64>,
    /// Override the preset's PPO timesteps (for every scenario).
    #[arg(long)]
    timesteps: Option<u64>,
    /// Override the preset's evaluation episodes per method.
    #[arg(long)]
    eval_episodes: Option<u64>,
    /// No progress display.
    #[arg(long)]
    quiet: bool,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let mut config = if args.full {
        StudyConfig::full(args.seed)
    } else {
        StudyConfig::quick(args.seed)
    };
    if let Some(s) = &args.scenarios {
        if s.is_empty() {
            user_bail!("--scenarios needs at least one name");
        }
        config.scenarios = s.clone();
    }
    if let Some(n) = args.demonstrations {
        config.demonstrations_per_mode = n;
    }
    if let Some(n) = args.timesteps {
        config.switcher.ppo.total_timesteps = n;
        config.switcher_timesteps.clear();
    }
    if let Some(n) = args.eval_episodes {
        config.eval_episodes = n;
    }
    if config.demonstrations_per_mode < 64
        || config.switcher.ppo.total_timesteps == 0
        || config.eval_episodes == 0
    {
        user_bail!("--demonstrations must be ≥ 64 and --timesteps, --eval-episodes ≥ 1");
    }
    let stages: usize = config.scenarios.iter().map(|s| config.stage_count(s)).sum();
    let bar = crate::progress::bar(
        stages as u64,
        "[{bar:25}] {pos}/{len} stages · {msg} · {elapsed}",
        args.quiet,
    );
    let quiet = args.quiet;
    let mut current = String::new();
    let mut on_event = |e: StudyEvent| match e {
        StudyEvent::Start {
            scenario, stage, ..
        } => {
            current = format!("{scenario} · {}", stage.name());
            bar.set_message(current.clone());
        }
        StudyEvent::Progress(f, msg) => {
            bar.set_message(format!(
                "{current} · {:.0} % · {msg}",
                100.0 * f.clamp(0.0, 1.0)
            ));
        }
        StudyEvent::Done { seconds, reused } => {
            bar.inc(1);
            let line = format!(
                "{current}: {:.1} s{}",
                seconds,
                if reused { " (kept)" } else { "" }
            );
            if quiet {
            } else if bar.is_hidden() {
                // No terminal (a log file, CI): one line per stage instead of a bar.
                eprintln!("{line}");
            } else {
                bar.println(line);
            }
        }
    };
    let unknown: Vec<&String> = config
        .scenarios
        .iter()
        .filter(|s| !PAPER_SCENARIOS.contains(&s.as_str()) && !std::path::Path::new(s).exists())
        .collect();
    if !unknown.is_empty() {
        user_bail!(
            "unknown scenarios {unknown:?}; built-in: {}",
            PAPER_SCENARIOS.join(", ")
        );
    }
    let outcome = run_study(&args.out, &config, args.resume, &mut on_event)
        .map_err(|e| anyhow::Error::new(crate::error::UserError(e.to_string())));
    bar.finish_and_clear();
    let outcome = outcome?;
    println!(
        "{} preset · {} scenarios · {:.1} s",
        config.preset,
        outcome.scenarios.len(),
        outcome.seconds
    );
    for s in &outcome.scenarios {
        let held = s.claims.iter().filter(|c| c.holds).count();
        let line: Vec<String> = s
            .results
            .iter()
            .map(|r| format!("{} {:.2}", r.name, r.metrics.reward_mean))
            .collect();
        println!(
            "  {:17} claims {held}/{} · reward: {}",
            s.name,
            s.claims.len(),
            line.join(", ")
        );
        for c in s.claims.iter().filter(|c| !c.holds) {
            println!("    ✗ {} ({})", c.claim, c.detail);
        }
    }
    println!("  wrote {}", args.out.join("report.md").display());
    println!("  wrote {}", args.out.join("results.json").display());
    Ok(())
}

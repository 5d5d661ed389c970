//! `nearmiss survey make|analyze`: the paper's user study.

use anyhow::Result;
use nearmiss_serve::survey::make::{make, MakeConfig, PAPER_METHODS};
use nearmiss_survey::{analyze, write_csv, write_figure, write_json, Store};
use std::path::PathBuf;

/// `nearmiss survey …`.
#[derive(clap::Subcommand)]
pub enum Survey {
    /// Make a survey from a run's recorded episodes: the same episodes for every method.
    Make(MakeArgs),
    /// Analyse a survey's answers: each method's mean rating with its 95 % interval, Welch's
    /// t-test and Mann–Whitney U between H-ReIL and each method, the figure, a CSV.
    Analyze(AnalyzeArgs),
}

/// Flags of `nearmiss survey make`.
#[derive(clap::Args)]
#[command(
    after_help = "The run's recordings: RUN/SCENARIO/eval/recordings.json (nearmiss reproduce records 40 episodes of every method), RUN/eval/recordings.json, or RUN itself (nearmiss eval --record N --out FILE writes one beside FILE).\n\nExample:\n  nearmiss survey make --run runs/full --scenario merge --per-method 18 --out surveys/merge\n  nearmiss serve --survey surveys/merge"
)]
pub struct MakeArgs {
    /// The run directory (or a recordings file).
    #[arg(long)]
    run: PathBuf,
    /// The scenario.
    #[arg(long)]
    scenario: String,
    /// Trajectories per method (the paper: 18).
    #[arg(long, default_value_t = 18)]
    per_method: usize,
    /// Methods, comma-separated (the paper's four by default).
    #[arg(long, value_delimiter = ',', default_values_t = PAPER_METHODS.map(String::from))]
    methods: Vec<String>,
    /// Attention checks mixed among the trajectories.
    #[arg(long, default_value_t = 2)]
    attention_checks: usize,
    /// Seed of the episode choice and of each participant's order.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The survey's id (default SCENARIO-SEED).
    #[arg(long)]
    id: Option<String>,
    /// The survey directory to create.
    #[arg(long)]
    out: PathBuf,
}

/// Flags of `nearmiss survey analyze`.
#[derive(clap::Args)]
pub struct AnalyzeArgs {
    /// The answers database (SURVEY/answers.sqlite).
    db: PathBuf,
    /// Also write every answer as CSV here.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Also draw the figure (ratings.png, ratings.svg) into this directory.
    #[arg(long)]
    figure: Option<PathBuf>,
    /// Also write the analysis as JSON here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the analysis as JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// Runs the command.
pub fn run(cmd: Survey) -> Result<()> {
    match cmd {
        Survey::Make(a) => {
            let config = MakeConfig {
                run: a.run,
                scenario: a.scenario,
                per_method: a.per_method,
                methods: a.methods,
                seed: a.seed,
                attention_checks: a.attention_checks,
                id: a.id,
                out: a.out.clone(),
            };
            let s = make(&config)?;
            println!(
                "survey {}: {} trajectories ({} methods × {}) and {} attention checks in {}",
                s.id,
                s.trajectories.len(),
                config.methods.len(),
                config.per_method,
                s.attention_checks.len(),
                a.out.display()
            );
            println!("serve it: nearmiss serve --survey {}", a.out.display());
            Ok(())
        }
        Survey::Analyze(a) => {
            let (store, survey) = Store::open_existing(&a.db)?;
            let answers = store.answers()?;
            let analysis = analyze(&survey, &answers, &store.participants()?);
            if let Some(p) = &a.csv {
                write_csv(p, &survey, &answers)?;
            }
            if let Some(d) = &a.figure {
                std::fs::create_dir_all(d)?;
                write_figure(d, &analysis)?;
            }
            if let Some(p) = &a.out {
                write_json(p, &analysis)?;
            }
            if a.json {
                println!("{}", serde_json::to_string_pretty(&analysis)?);
            } else {
                print!("{}", analysis.to_text());
            }
            Ok(())
        }
    }
}

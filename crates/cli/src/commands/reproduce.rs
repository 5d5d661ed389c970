//! `nearmiss reproduce`: the paper's whole study in one command.

use crate::commands::run::load_scenario;
use crate::user_bail;
use anyhow::Result;
use nearmiss_scenarios::Scenario;
use nearmiss_study::claims::Verdict;
use nearmiss_study::many::{run_seeds, seed_dir, SeedsSummary};
use nearmiss_study::pipeline::{stage_count, StudyOutcome};
use nearmiss_study::report::{mode_checks, verdict_mark};
use nearmiss_study::{
    run_study, DecisionRule, StudyConfig, StudyEvent, CAMERA_SCENARIOS, PAPER_SCENARIOS,
};
use std::path::PathBuf;
use std::sync::Arc;

/// `--decision`'s values.
#[derive(Clone, Copy, clap::ValueEnum)]
enum DecisionArg {
    /// Sampled from the policy, as PPO trained it.
    Sampled,
    /// The most probable mode.
    Greedy,
    /// Whichever earns the higher mean reward on the selection episodes.
    Select,
}

/// Flags of `nearmiss reproduce`.
#[derive(clap::Args)]
#[command(
    after_help = "For every scenario: collect demonstrations of each mode → train the branched CoIL network and the plain IL baseline → train the H-ReIL high-level policy with PPO → evaluate hreil, il, aggressive, timid and random on the same episodes → draw the figures. Writes OUT/report.md, OUT/results.json, OUT/config.json and one directory per scenario (data/, models/, eval/, figures/).\n\nPresets: --quick (the default: minutes), --full (the paper's 80,000 demonstrations per mode) and --camera (the paper's CARLA half: the camera variants of the scenarios, 100 demonstrations per mode, camera networks, the high level on their features; 300 evaluation episodes). Every purpose (demonstrations per mode, training, PPO, evaluation, ...) draws its episodes from a seed derived by hashing (master seed, purpose, scenario, index); config.json lists them. Claims are judged on paired statistics over the same held-out episodes (5,000 per method in the state presets; report.md says how).\n\nWith --seeds K (or a list such as --seeds 3,17,40) the study runs at each master seed into OUT/seed-S/ and OUT/summary.md says per scenario and claim at how many seeds it holds, with every metric's mean and 95 % interval across seeds.\n\nExamples:\n  nearmiss reproduce --quick --out runs/quick\n  nearmiss reproduce --full --out runs/full --seed 3\n  nearmiss reproduce --quick --scenarios halting-car,merge --out runs/two\n  nearmiss reproduce --full --out runs/full --resume     # continue an interrupted study\n  nearmiss reproduce --quick --seeds 5 --out runs/five    # master seeds 0..4"
)]
pub struct Args {
    /// The quick preset (default).
    #[arg(long, conflicts_with = "full")]
    quick: bool,
    /// The camera preset: the paper's CARLA half (100 demonstrations per mode, camera
    /// networks, the high level on their features) on the scenarios' camera variants.
    #[arg(long, conflicts_with_all = ["quick", "full"])]
    camera: bool,
    /// The full preset: paper-scale data.
    #[arg(long)]
    full: bool,
    /// Output directory (must be new or empty, unless --resume).
    #[arg(long, default_value = "runs/reproduce")]
    out: PathBuf,
    /// Master seed.
    #[arg(long, default_value_t = 0, conflicts_with = "seeds")]
    seed: u64,
    /// Run the study at many master seeds: a count K (seeds 0..K-1) or a comma-separated list.
    #[arg(long)]
    seeds: Option<String>,
    /// Scenarios, comma-separated (built-in names or files; default: the paper's five).
    #[arg(long, value_delimiter = ',')]
    scenarios: Option<Vec<String>>,
    /// Continue a study in OUT made with the same flags, keeping finished stages.
    #[arg(long)]
    resume: bool,
    /// Override the preset's demonstration episodes per mode.
    #[arg(long, value_parser = crate::bounds::demonstrations)]
    demonstrations: Option<u64>,
    /// Override the preset's upper bound on imitation epochs (CoIL and IL, every scenario).
    #[arg(long, value_parser = crate::bounds::epochs)]
    epochs: Option<usize>,
    /// Override the preset's imitation samples per epoch (CoIL and IL, every scenario).
    #[arg(long, value_parser = crate::bounds::samples_per_epoch)]
    samples_per_epoch: Option<usize>,
    /// Override the preset's PPO timesteps (for every scenario).
    #[arg(long, value_parser = crate::bounds::timesteps)]
    timesteps: Option<u64>,
    /// Override the preset's evaluation episodes per method.
    #[arg(long, value_parser = crate::bounds::episodes)]
    eval_episodes: Option<u64>,
    /// Override the preset's episodes that choose among CoIL restarts (--coil-restarts) and
    /// H-ReIL's decision rule.
    #[arg(long, value_parser = crate::bounds::episodes)]
    selection_episodes: Option<u64>,
    /// How H-ReIL picks its mode in evaluation (written into its model card): sampled from
    /// its policy, greedy (the most probable mode), or select: whichever earns the higher
    /// mean reward on the selection episodes (the state presets' default; the camera
    /// preset samples).
    #[arg(long, value_enum)]
    decision: Option<DecisionArg>,
    /// Train SCENARIO's modes on the demonstrations in DIR (or DIR/SCENARIO) instead of its
    /// experts': the files people drove on `nearmiss serve`'s drive page, every mode's
    /// `MODE-PERSON.parquet` (repeatable). Such a scenario gets no noise injection or DAgger.
    #[arg(long, value_name = "SCENARIO=DIR")]
    human_demonstrations: Vec<String>,
    /// Noise-injected demonstrations (DART) for SCENARIO: each expert also drives with
    /// steering errors of this standard deviation (radians) while the clean expert labels
    /// every state; 0 turns the preset's off (repeatable; e.g. wrong-direction=0.02).
    #[arg(long, value_name = "SCENARIO=SIGMA")]
    noise_injection: Vec<String>,
    /// DAgger rounds for SCENARIO after the first CoIL training; 0 turns the preset's off
    /// (repeatable; e.g. merge=2).
    #[arg(long, value_name = "SCENARIO=ROUNDS")]
    dagger_rounds: Vec<String>,
    /// Switched demonstrations for SCENARIO (on or off): each mode's expert also labels
    /// episodes driven by the experts switched at random, the states H-ReIL hands a mode
    /// (repeatable; e.g. wrong-direction=off).
    #[arg(long, value_name = "SCENARIO=on|off")]
    switched_demonstrations: Vec<String>,
    /// CoIL networks trained for SCENARIO from different seeds, of which the study keeps the
    /// one whose learned modes drive closest to their experts on episodes of their own; 1
    /// trains one (repeatable; e.g. merge=3).
    #[arg(long, value_name = "SCENARIO=RUNS")]
    coil_restarts: Vec<String>,
    /// How many times as often SCENARIO's CoIL network draws a keyframe (an episode's first
    /// step, or a step whose steering jumps) as another sample; 1 turns the preset's off
    /// (repeatable; e.g. merge=10).
    #[arg(long, value_name = "SCENARIO=TIMES")]
    keyframe_weight: Vec<String>,
    /// No progress display.
    #[arg(long)]
    quiet: bool,
}

/// `SCENARIO=VALUE` of a per-scenario flag, for a scenario the study runs (a built-in name or
/// a file of `--scenarios`): the scenario and the value. The study's per-scenario settings are
/// keyed by the scenario's own name, which for a file is the one inside it.
fn scenario_value<'a>(
    config: &StudyConfig,
    flag: &str,
    given: &'a str,
    example: &str,
) -> Result<(Arc<Scenario>, &'a str)> {
    let Some((name, value)) = given.split_once('=') else {
        user_bail!("{flag} {given:?}: expected SCENARIO=VALUE, e.g. {example}");
    };
    if !config.scenarios.iter().any(|s| s == name) {
        user_bail!("{flag} {name}: the study does not run {name} (--scenarios)");
    }
    Ok((load_scenario(name)?, value))
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let mut config = if args.full {
        StudyConfig::full(args.seed)
    } else if args.camera {
        StudyConfig::camera(args.seed)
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
        config.scenario_demonstrations.clear();
    }
    if let Some(n) = args.timesteps {
        config.high_level.ppo.total_timesteps = n;
        config.high_level_timesteps.clear();
    }
    if let Some(n) = args.eval_episodes {
        config.eval_episodes = n;
    }
    if let Some(n) = args.selection_episodes {
        config.selection_episodes = Some(n);
    }
    if let Some(d) = args.decision {
        config.decision = match d {
            DecisionArg::Sampled => DecisionRule::Sampled,
            DecisionArg::Greedy => DecisionRule::Greedy,
            DecisionArg::Select => DecisionRule::Select,
        };
    }
    let trainings = std::iter::once(&mut config.imitation)
        .chain(std::iter::once(&mut config.plain_imitation))
        .chain(config.scenario_imitation.values_mut());
    for t in trainings {
        if let Some(e) = args.epochs {
            t.max_epochs = e;
            t.patience = t.patience.min(e);
        }
        if let Some(n) = args.samples_per_epoch {
            t.samples_per_epoch = n;
        }
    }
    for given in &args.noise_injection {
        let (scenario, sigma) = scenario_value(&config, "--noise-injection", given, "merge=0.02")?;
        let name = scenario.name();
        match sigma.parse::<f64>() {
            Ok(0.0) => {
                config.noise_injection.remove(name);
            }
            Ok(v) if v.is_finite() && v > 0.0 && v <= 0.5 => {
                config.noise_injection.insert(name.to_string(), v);
            }
            _ => user_bail!(
                "--noise-injection {given:?}: the steering noise must be a number of radians in [0, 0.5]"
            ),
        }
    }
    for given in &args.dagger_rounds {
        let (scenario, rounds) = scenario_value(&config, "--dagger-rounds", given, "merge=2")?;
        let name = scenario.name();
        match rounds.parse::<u32>() {
            Ok(0) => {
                config.dagger_rounds.remove(name);
            }
            Ok(k) if k <= 10 => {
                config.dagger_rounds.insert(name.to_string(), k);
            }
            _ => user_bail!("--dagger-rounds {given:?}: the rounds must be an integer in 0..=10"),
        }
    }
    for given in &args.coil_restarts {
        let (scenario, runs) = scenario_value(&config, "--coil-restarts", given, "merge=3")?;
        let name = scenario.name();
        match runs.parse::<u32>() {
            Ok(1) => {
                config.coil_restarts.remove(name);
            }
            Ok(_) if !scenario.cameras.is_empty() => user_bail!(
                "--coil-restarts {given:?}: restarts are for state networks; {name} trains a camera network"
            ),
            Ok(k) if (2..=10).contains(&k) => {
                config.coil_restarts.insert(name.to_string(), k);
            }
            _ => user_bail!("--coil-restarts {given:?}: the runs must be an integer in 1..=10"),
        }
    }
    for given in &args.keyframe_weight {
        let (scenario, times) = scenario_value(&config, "--keyframe-weight", given, "merge=10")?;
        let name = scenario.name();
        let weight = match times.parse::<usize>() {
            Ok(w) if (1..=crate::bounds::MAX_KEYFRAME_WEIGHT).contains(&w) => w,
            _ => user_bail!(
                "--keyframe-weight {given:?}: the weight must be an integer in 1..={}",
                crate::bounds::MAX_KEYFRAME_WEIGHT
            ),
        };
        let training = config
            .scenario_imitation
            .entry(name.to_string())
            .or_insert_with(|| config.imitation.clone());
        training.keyframe_weight = (weight > 1).then_some(weight);
    }
    for given in &args.switched_demonstrations {
        let (scenario, on) = scenario_value(
            &config,
            "--switched-demonstrations",
            given,
            "wrong-direction=on",
        )?;
        let name = scenario.name().to_string();
        match on {
            "on" => config.switched_demonstrations.insert(name),
            "off" => config.switched_demonstrations.remove(&name),
            _ => user_bail!("--switched-demonstrations {given:?}: expected on or off"),
        };
    }
    for given in &args.human_demonstrations {
        let (scenario, dir) = scenario_value(
            &config,
            "--human-demonstrations",
            given,
            "merge=human-demonstrations",
        )?;
        let name = scenario.name();
        let files = nearmiss_study::human::human_files(&scenario, std::path::Path::new(dir))?;
        config.noise_injection.remove(name);
        config.dagger_rounds.remove(name);
        config.switched_demonstrations.remove(name);
        config.human_demonstrations.insert(name.to_string(), files);
    }
    if config.demonstrations_per_mode < 64
        || config.high_level.ppo.total_timesteps == 0
        || config.eval_episodes == 0
    {
        user_bail!("--demonstrations must be ≥ 64 and --timesteps, --eval-episodes ≥ 1");
    }
    let unknown: Vec<&String> = config
        .scenarios
        .iter()
        .filter(|s| {
            nearmiss_scenarios::Scenario::builtin(s).is_none() && !std::path::Path::new(s).exists()
        })
        .collect();
    if !unknown.is_empty() {
        user_bail!(
            "unknown scenarios {unknown:?}; built-in: {} and their camera variants ({})",
            PAPER_SCENARIOS.join(", "),
            CAMERA_SCENARIOS.join(", ")
        );
    }
    let seeds = match &args.seeds {
        Some(text) => Some(parse_seeds(text)?),
        None => None,
    };
    let runs = seeds.as_ref().map_or(1, Vec::len);
    let stages: usize = config
        .scenarios
        .iter()
        .map(|s| stage_count(&config, s))
        .sum();
    let bar = crate::progress::bar(
        (stages * runs) as u64,
        "[{bar:25}] {pos}/{len} stages · {msg} · {elapsed}",
        args.quiet,
    );
    let quiet = args.quiet;
    let mut current = String::new();
    let mut on_event = |run: usize, e: StudyEvent| match e {
        StudyEvent::Start {
            scenario, stage, ..
        } => {
            current = match &seeds {
                Some(s) => format!(
                    "seed {} ({}/{}) · {scenario} · {}",
                    s[run],
                    run + 1,
                    s.len(),
                    stage.name()
                ),
                None => format!("{scenario} · {}", stage.name()),
            };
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
    if let Some(seeds) = &seeds {
        let done = run_seeds(&args.out, &config, seeds, args.resume, &mut on_event);
        bar.finish_and_clear();
        let (summary, seconds) = done?;
        print_summary(&config, &summary, seconds);
        for &seed in seeds {
            println!(
                "  wrote {}",
                seed_dir(&args.out, seed).join("report.md").display()
            );
        }
        println!("  wrote {}", args.out.join("summary.md").display());
        println!("  wrote {}", args.out.join("summary.json").display());
        return Ok(());
    }
    let outcome = run_study(&args.out, &config, args.resume, &mut |e| on_event(0, e));
    bar.finish_and_clear();
    let outcome = outcome?;
    print_outcome(&config, &outcome);
    println!("  wrote {}", args.out.join("report.md").display());
    println!("  wrote {}", args.out.join("results.json").display());
    Ok(())
}

/// The multi-seed summary's first lines: per scenario, at how many seeds each claim holds.
pub fn print_summary(config: &StudyConfig, summary: &SeedsSummary, seconds: f64) {
    let k = summary.seeds.len();
    println!(
        "{} preset · {k} seeds · {} scenarios · {:.1} s",
        config.preset,
        summary.scenarios.len(),
        seconds
    );
    for s in &summary.scenarios {
        let line: Vec<String> = s
            .claims
            .iter()
            .map(|c| format!("{} {}/{k}", c.id, c.counts.holds))
            .collect();
        println!("  {:17} holds: {}", s.name, line.join(", "));
    }
}

fn print_outcome(config: &StudyConfig, outcome: &StudyOutcome) {
    println!(
        "{} preset · seed {} · {} scenarios · {:.1} s",
        config.preset,
        config.seed,
        outcome.scenarios.len(),
        outcome.seconds
    );
    for s in &outcome.scenarios {
        let held = s
            .claims
            .iter()
            .filter(|c| c.verdict == Verdict::Holds)
            .count();
        let untestable = s
            .claims
            .iter()
            .filter(|c| c.verdict == Verdict::NotTestable)
            .count();
        let modes: Vec<String> = mode_checks(s)
            .iter()
            .map(|c| {
                format!(
                    "{} {:+.1} pp{}",
                    c.mode,
                    c.collision_delta_pp,
                    if c.within_bounds { "" } else { " (outside)" }
                )
            })
            .collect();
        println!(
            "  {:17} claims: {held}/{} hold, {untestable} not testable · learned vs expert collisions: {}",
            s.name,
            s.claims.len(),
            modes.join(", ")
        );
        for c in s
            .claims
            .iter()
            .filter(|c| !matches!(c.verdict, Verdict::Holds))
        {
            println!("    {} {} ({})", verdict_mark(c.verdict), c.claim, c.detail);
        }
    }
}

/// `K` (seeds 0..K-1) or a comma-separated list of distinct seeds.
fn parse_seeds(text: &str) -> Result<Vec<u64>> {
    let text = text.trim();
    let seeds: Vec<u64> = if text.contains(',') {
        text.split(',')
            .map(|t| t.trim().parse::<u64>())
            .collect::<Result<_, _>>()
            .map_err(|_| {
                crate::error::UserError(format!(
                    "--seeds {text:?}: expected a count K or a comma-separated list of seeds"
                ))
            })?
    } else {
        let k: u64 = text.parse().map_err(|_| {
            crate::error::UserError(format!(
                "--seeds {text:?}: expected a count K or a comma-separated list of seeds"
            ))
        })?;
        if k == 0 || k > 1000 {
            user_bail!("--seeds K needs 1 ≤ K ≤ 1000");
        }
        (0..k).collect()
    };
    let mut sorted = seeds.clone();
    sorted.sort_unstable();
    sorted.dedup();
    if sorted.len() != seeds.len() || seeds.is_empty() {
        user_bail!("--seeds {text:?}: the seeds must be distinct");
    }
    Ok(seeds)
}

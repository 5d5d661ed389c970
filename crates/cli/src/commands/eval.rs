//! `nearmiss eval`: the compared methods on the same episodes, with the paper's metrics.

use crate::commands::run::{load_scenario, SettingArg};
use crate::output::write_atomically;
use crate::user_bail;
use anyhow::Result;
use nearmiss_hreil::camera_model::is_camera_model;
use nearmiss_hreil::evaluation::{self, CameraModels, EvalConfig, MethodSummary, Models};
use nearmiss_hreil::high_level_policy::{run_paths, Decision};
use nearmiss_scenarios::seeds::{Purpose, SeedPlan};
use nearmiss_study::StudyConfig;
use std::path::{Path, PathBuf};

/// The configuration of the study that `run` (a scenario's directory in it) belongs to.
fn study_config(run: &Path) -> Option<StudyConfig> {
    let path = run.parent()?.join("config.json");
    let bytes = std::fs::read(path).ok()?;
    serde_json::from_slice(&bytes).ok()
}

/// Flags of `nearmiss eval`.
#[derive(clap::Args)]
#[command(
    after_help = "A run directory holds models/coil (train-il), models/il (train-il --plain) and models/hreil (train-high-level), as `nearmiss reproduce` writes them; --low-level/--il/--high-level point elsewhere. Every method drives the same episodes (common random numbers).\n\nEpisodes: without --seed, the run's held-out evaluation stream (a study's `evaluation[0]` seed from its config.json; elsewhere the evaluation seed of master seed 0). A --seed that the study trained on (demonstrations, PPO, ...) is refused unless --allow-training-episodes.\n\nOutput: RUN/eval/results.json if it does not exist yet; a study's own results there are kept (the new ones go to RUN/eval/results-seed-S.json) unless --overwrite. --out FILE writes elsewhere.\n\nExamples:\n  nearmiss eval --scenario halting-car --run runs/study/halting-car\n  nearmiss eval --scenario merge --run runs/m --methods hreil,timid --episodes 1000 --seed 7"
)]
pub struct Args {
    /// A built-in scenario name or a scenario file.
    #[arg(long)]
    scenario: String,
    /// The run directory.
    #[arg(long)]
    run: Option<PathBuf>,
    /// The low-level model: the branched CoIL network (default RUN/models/coil).
    #[arg(long = "low-level", alias = "coil")]
    low_level: Option<PathBuf>,
    /// The plain IL model (default RUN/models/il).
    #[arg(long)]
    il: Option<PathBuf>,
    /// H-ReIL's high-level policy, as train-high-level writes it (default RUN/models/hreil).
    #[arg(long = "high-level", alias = "hreil")]
    high_level: Option<PathBuf>,
    /// The modes are the rule-based experts (for a high-level policy trained with `train-high-level --experts`).
    #[arg(long, conflicts_with = "low_level")]
    experts: bool,
    /// Methods, comma-separated: hreil, il, random and the scenario's mode names.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "hreil,il,aggressive,timid,random"
    )]
    methods: Vec<String>,
    /// Episodes per method (the paper: 100; at most 10,000,000).
    #[arg(long, default_value_t = 1000, value_parser = crate::bounds::episodes)]
    episodes: u64,
    /// The episodes' seed, the same for every method (default: the run's evaluation stream).
    #[arg(long)]
    seed: Option<u64>,
    /// Allow a --seed whose episodes the study trained on.
    #[arg(long)]
    allow_training_episodes: bool,
    /// H-ReIL takes its most probable mode at each decision (default: as its model card says;
    /// a study records there which of the two drove better on its selection episodes).
    #[arg(long, conflicts_with = "sampled")]
    greedy: bool,
    /// H-ReIL samples its mode from its policy at each decision, as PPO trained it.
    #[arg(long)]
    sampled: bool,
    /// Replace RUN/eval/results.json even if it holds the study's results.
    #[arg(long)]
    overwrite: bool,
    /// Which settings to sample.
    #[arg(long, value_enum, default_value = "mixed")]
    setting: SettingArg,
    /// Where to write the results (default RUN/eval/results.json).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Record the first N episodes of every method, step by step, beside the results
    /// (`recordings.json`, or `recordings-seed-S.json` beside `results-seed-S.json`), for
    /// `nearmiss serve`'s replay page and `nearmiss survey make`.
    #[arg(long, default_value_t = 0, value_name = "N")]
    record: u64,
    /// Print the results as JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// Where the recordings go: beside the results, `results` in the name becoming `recordings`.
pub fn recordings_path(results: &Path) -> PathBuf {
    let name = results
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let renamed = if name.contains("results") {
        name.replacen("results", "recordings", 1)
    } else {
        format!("{name}.recordings.json")
    };
    results.with_file_name(renamed)
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let scenario = load_scenario(&args.scenario)?;
    if args.episodes == 0 {
        user_bail!("--episodes must be at least 1");
    }
    if args.run.is_none() && args.low_level.is_none() && args.il.is_none() && !args.experts {
        user_bail!(
            "give --run DIR (or --low-level/--il/--high-level model directories, or --experts)"
        );
    }
    let defaults = args.run.as_deref().map(run_paths);
    let pick = |given: &Option<PathBuf>, default: Option<PathBuf>, needed: bool| {
        given.clone().or(default.filter(|d| needed && d.exists()))
    };
    let wants = |m: &str| args.methods.iter().any(|x| x == m);
    let uses_coil = !args.experts && args.methods.iter().any(|m| m != "il");
    let coil = pick(
        &args.low_level,
        defaults.as_ref().map(|d| d.0.clone()),
        uses_coil,
    );
    let il = pick(
        &args.il,
        defaults.as_ref().map(|d| d.1.clone()),
        wants("il"),
    );
    let hreil = pick(
        &args.high_level,
        defaults.as_ref().map(|d| d.2.clone()),
        wants("hreil"),
    );
    if !args.experts && uses_coil && coil.is_none() {
        user_bail!(
            "no CoIL model: {} does not exist; pass --low-level DIR, or --experts to switch between the rule-based experts",
            defaults.as_ref().map_or("RUN/models/coil".into(), |d| d.0.display().to_string())
        );
    }
    // A camera network's modes (train-il --camera): every method drives from its features.
    let camera = match coil.as_deref() {
        Some(d) if is_camera_model(d) => Some(CameraModels::load(
            &scenario,
            d,
            il.as_deref(),
            hreil.as_deref(),
        )?),
        _ => None,
    };
    let models = match camera {
        Some(_) => Models::default(),
        None => Models::load(&scenario, coil.as_deref(), il.as_deref(), hreil.as_deref())?,
    };
    let methods = match &camera {
        Some(c) => evaluation::camera_methods(&scenario, c, &args.methods)?,
        None => evaluation::methods(&scenario, &models, &args.methods)?,
    };
    let own_decision = match &camera {
        Some(c) => c.hreil.as_ref(),
        None => models.hreil.as_ref(),
    }
    .map(|h| h.decision);
    let study = args.run.as_deref().and_then(study_config);
    let default_seed = match &study {
        Some(c) => c.eval_seed(scenario.name()),
        None => SeedPlan::new(0).seed(Purpose::Evaluation, scenario.name(), 0),
    };
    let seed = args.seed.unwrap_or(default_seed);
    if let (Some(c), false) = (&study, args.allow_training_episodes) {
        let modes = scenario.mode_count() as u64;
        if let Some(p) = c
            .seed_plan()
            .training_purpose_of(seed, scenario.name(), modes.max(8))
        {
            user_bail!(
                "--seed {seed} is the study's {p} stream: it trained on those episodes. Leave --seed out for its held-out evaluation episodes, or pass --allow-training-episodes"
            );
        }
    }
    let config = EvalConfig {
        decision: if args.greedy {
            Some(Decision::Greedy)
        } else if args.sampled {
            Some(Decision::Sampled)
        } else {
            None
        },
        episodes: args.episodes,
        seed,
        setting: args.setting.into(),
        decision_steps: None,
        record: args.record.min(args.episodes),
    };
    let out = args.out.clone().or_else(|| {
        args.run.as_ref().map(|r| {
            let own = r.join("eval").join("results.json");
            if own.exists() && !args.overwrite {
                r.join("eval").join(format!("results-seed-{seed}.json"))
            } else {
                own
            }
        })
    });
    if args.record > 0 && out.is_none() {
        user_bail!(
            "--record needs --out FILE or --run DIR: the recordings are written beside the results"
        );
    }
    // Before the evaluation, so that a bad --out fails at once.
    if let Some(path) = &out {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| {
                anyhow::Error::new(e).context(format!("creating {}", dir.display()))
            })?;
        }
        nearmiss_output::check_writable(path)?;
        if args.record > 0 {
            nearmiss_output::check_writable(&recordings_path(path))?;
        }
    }
    let start = std::time::Instant::now();
    let results = match &camera {
        Some(c) => evaluation::evaluate_camera(&scenario, c, &methods, &config)?,
        None => evaluation::evaluate(&scenario, &models, &methods, &config)?,
    };
    let secs = start.elapsed().as_secs_f64();
    let summaries: serde_json::Map<String, serde_json::Value> = results
        .iter()
        .map(|r| {
            (
                r.name.clone(),
                serde_json::to_value(MethodSummary::from(r)).unwrap_or_default(),
            )
        })
        .collect();
    let doc = serde_json::json!({
        "scenario": scenario.name(),
        "seed": seed,
        "episodes": args.episodes,
        "decision": config.decision.or(own_decision).map(Decision::name),
        "methods": summaries,
    });
    let text = serde_json::to_string_pretty(&doc)?;
    if let Some(path) = &out {
        write_atomically(path, text.as_bytes())?;
        if args.record > 0 {
            let recordings = evaluation::Recordings::of(&scenario, seed, config.setting, &results);
            write_atomically(&recordings_path(path), &serde_json::to_vec(&recordings)?)?;
        }
    }
    if args.json {
        println!("{text}");
    } else {
        println!(
            "{} · {} episodes per method · seed {} · {:.1} s",
            scenario.name(),
            args.episodes,
            seed,
            secs
        );
        print!(
            "{}",
            evaluation::markdown_table(&results, &scenario.spec.mode_names())
        );
        if let Some(p) = out {
            println!("wrote {}", p.display());
        }
    }
    Ok(())
}

//! `nearmiss run`: episodes of a scenario under a policy, summarised with the paper's metrics.

use crate::output::write_atomically;
use crate::user_bail;
use anyhow::Result;
use nearmiss_scenarios::{run_episode, run_episodes, Env, Metrics, Scenario, SettingChoice};
use nearmiss_sim::render::{GifRecorder, RenderOptions};
use std::path::PathBuf;
use std::sync::Arc;

/// Flags of `nearmiss run`.
#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  nearmiss run --scenario halting-car --policy aggressive --episodes 1000\n  nearmiss run --scenario merge --policy random-mode --setting difficult --json\n  nearmiss run --scenario cross-traffic --policy timid --episodes 1 --render ep.gif"
)]
pub struct Args {
    /// A built-in scenario name or a scenario file.
    #[arg(long)]
    pub scenario: String,
    /// A mode name (`aggressive`, `timid`, …), `random-mode`, `hand-switch`, `noisy:SD:MODE`
    /// (the mode's expert with steering errors of SD radians; `noisy:SD,ACCEL_SD:MODE` adds
    /// acceleration errors of ACCEL_SD m/s²), `il:DIR` (a plain IL network),
    /// `mode:DIR:MODE` (one branch of a branched network) or `hreil:RUN` (H-ReIL: a study's
    /// scenario directory, its high-level policy over its learned modes).
    #[arg(long)]
    pub policy: String,
    /// Number of episodes (at most 10,000,000).
    #[arg(long, default_value_t = 100, value_parser = crate::bounds::episodes)]
    pub episodes: u64,
    /// Master seed; episode k's draws derive from (seed, scenario, k).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Which settings to sample.
    #[arg(long, value_enum, default_value = "mixed")]
    pub setting: SettingArg,
    /// Write an animated GIF of the first episode.
    #[arg(long, value_name = "OUT.gif")]
    pub render: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// `--setting`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum SettingArg {
    /// Difficult or easy with the scenario's probability.
    Mixed,
    /// Always difficult.
    Difficult,
    /// Always easy.
    Easy,
}

impl From<SettingArg> for SettingChoice {
    fn from(s: SettingArg) -> Self {
        match s {
            SettingArg::Mixed => SettingChoice::Mixed,
            SettingArg::Difficult => SettingChoice::Difficult,
            SettingArg::Easy => SettingChoice::Easy,
        }
    }
}

/// Loads a scenario by name or path (its `SpecError` is the user's).
pub fn load_scenario(name: &str) -> Result<Arc<Scenario>> {
    Ok(Scenario::load(name).map(Arc::new)?)
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let scenario = load_scenario(&args.scenario)?;
    let source = nearmiss_hreil::resolve(&scenario, &args.policy)?;
    if args.episodes == 0 {
        user_bail!("--episodes must be at least 1");
    }
    if let Some(path) = &args.render {
        // The animation is a GIF: a .png holding GIF bytes would fool every viewer.
        let ext = path.extension().and_then(|e| e.to_str());
        if !ext.is_some_and(|e| e.eq_ignore_ascii_case("gif")) {
            user_bail!(
                "--render {}: the animation is written as a GIF; give a file name ending in .gif \
                 (`nearmiss render` draws single frames to .png or .svg)",
                path.display()
            );
        }
    }
    let choice = SettingChoice::from(args.setting);
    let make = || source.make();
    if let Some(path) = &args.render {
        nearmiss_output::check_writable(path)?;
    }
    let start = std::time::Instant::now();
    let episodes = run_episodes(&scenario, make, choice, args.seed, args.episodes)?;
    let wall = start.elapsed().as_secs_f64();
    let m = Metrics::of(&episodes);
    if let Some(path) = &args.render {
        let mut env = Env::new(Arc::clone(&scenario), choice);
        let mut policy = make();
        let mut gif = GifRecorder::new(
            RenderOptions {
                pixels_per_metre: 5.0,
                antialias: false,
                ..Default::default()
            },
            10,
        );
        let mut err = None;
        run_episode(&mut env, &mut policy, args.seed, 0, |rec| {
            if err.is_none() {
                err = gif.push(rec.env.world()).err();
            }
        })?;
        if let Some(e) = err {
            anyhow::bail!("rendering failed: {e}");
        }
        write_atomically(path, &gif.finish()?)?;
        eprintln!("wrote {}", path.display());
    }
    let steps: u64 = episodes.iter().map(|e| e.steps as u64).sum();
    if args.json {
        let mut v = serde_json::to_value(m)?;
        v["scenario"] = scenario.name().into();
        v["policy"] = args.policy.clone().into();
        v["seed"] = args.seed.into();
        v["steps"] = steps.into();
        println!("{}", serde_json::to_string(&v)?);
    } else {
        println!(
            "{} · {} · {} episodes · seed {}",
            scenario.name(),
            args.policy,
            m.episodes,
            args.seed
        );
        println!(
            "  reward            {:>9.3} ± {:.3} (95 % CI)",
            m.reward_mean, m.reward_ci95
        );
        println!(
            "  collision rate    {:>9.3}  over {} difficult episodes",
            m.collision_rate, m.difficult_episodes
        );
        println!("  success rate      {:>9.3}", m.success_rate);
        println!(
            "  completion time   {:>9.2} s (episodes that arrived)",
            m.completion_time_mean
        );
        println!("  ({steps} steps in {wall:.2} s)");
    }
    Ok(())
}

//! `nearmiss train-high-level`: the H-ReIL high-level policy, trained with PPO.

use crate::commands::run::load_scenario;
use crate::user_bail;
use anyhow::Result;
use nearmiss_hreil::camera_high_level::train_camera_high_level;
use nearmiss_hreil::camera_model::is_camera_model;
use nearmiss_hreil::high_level_policy::{train_high_level, HighLevelConfig, HighLevelInput};
use std::path::PathBuf;

/// Flags of `nearmiss train-high-level`.
#[derive(clap::Args)]
#[command(
    after_help = "The policy chooses a mode every t_s low-level steps (--decision-steps; default: the scenario's decision_steps) and is trained with PPO on mixed difficult/easy episodes. Writes OUT/model.json (card and weights), OUT/training.csv (one row per update: episodic_return, policy_loss, value_loss, entropy, approx_kl, clip_fraction, explained_variance, steps_per_second) and OUT/checkpoints/.\n\nOver a camera network (`train-il --camera`), on a camera scenario: the policy reads the network's features (its frozen encoders' output, computed once per step and shared with the branch that drives), as in the paper's CARLA networks.\n\nExamples:\n  nearmiss train-high-level --scenario halting-car --low-level models/coil --out models/hreil\n  nearmiss train-high-level --scenario halting-car --experts --out models/hreil-experts --timesteps 100000\n  nearmiss train-high-level --scenario cross-traffic-camera --low-level models/camera-coil --out models/camera-hreil --timesteps 20000"
)]
pub struct Args {
    /// A built-in scenario name or a scenario file.
    #[arg(long)]
    scenario: String,
    /// The branched low-level model (`nearmiss train-il`, with or without --camera) whose
    /// modes are switched.
    #[arg(long, required_unless_present = "experts", conflicts_with = "experts")]
    low_level: Option<PathBuf>,
    /// Switch between the rule-based experts instead of learned modes.
    #[arg(long)]
    experts: bool,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// High-level environment steps to train for.
    #[arg(long, default_value_t = 200_000, value_parser = crate::bounds::timesteps)]
    timesteps: u64,
    /// Master seed: PPO's environments, initialisation, action sampling and minibatches draw
    /// from its `ppo` stream of the seed plan (never the episodes `eval` uses by default).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Parallel environments (at most 1,024).
    #[arg(long, default_value_t = 16, value_parser = crate::bounds::num_envs)]
    num_envs: usize,
    /// t_s: low-level steps per decision.
    #[arg(long, value_parser = crate::bounds::decision_steps)]
    decision_steps: Option<u32>,
    /// Steps per environment per rollout (at most 65,536, and --num-envs × --num-steps at most
    /// 1,048,576).
    #[arg(long, default_value_t = 128, value_parser = crate::bounds::num_steps)]
    num_steps: usize,
    /// Adam learning rate (annealed to 0).
    #[arg(long, default_value_t = 2.5e-4, value_parser = crate::bounds::learning_rate)]
    learning_rate: f64,
    /// Entropy bonus coefficient.
    #[arg(long, default_value_t = 0.01, value_parser = crate::bounds::ent_coef)]
    ent_coef: f64,
    /// Rewards are multiplied by this for learning.
    #[arg(long, default_value_t = 0.01, value_parser = crate::bounds::reward_scale)]
    reward_scale: f64,
    /// Hard-case training: draw the situations of a share of the training episodes from this
    /// failure proposal (`proposal.json` of `nearmiss stress --cases DIR`), the rest from the
    /// scenario's own distribution.
    #[arg(long, value_name = "PROPOSAL.json")]
    stress: Option<PathBuf>,
    /// With --stress: the share of episodes drawn from the proposal.
    #[arg(long, default_value_t = 0.5, requires = "stress", value_parser = crate::bounds::probability)]
    stress_share: f64,
    /// Continue from OUT/checkpoints (same flags; --timesteps may grow).
    #[arg(long)]
    resume: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let mut scenario = load_scenario(&args.scenario)?;
    if let Some(path) = &args.stress {
        let mixture = crate::commands::stress::load_proposal(path, &scenario, args.stress_share)?;
        let mut s = (*scenario).clone();
        s.situations = Some(std::sync::Arc::new(mixture));
        scenario = std::sync::Arc::new(s);
    }
    // Each flag is bounded by its parser; the rollout buffer by their product.
    if args.num_envs * args.num_steps > crate::bounds::MAX_ROLLOUT {
        user_bail!(
            "--num-envs {} × --num-steps {} = {} rollout rows; at most {} fit the rollout buffer",
            args.num_envs,
            args.num_steps,
            args.num_envs * args.num_steps,
            crate::bounds::MAX_ROLLOUT
        );
    }
    if let Some(d) = &args.low_level {
        if !d.join("model.json").exists() {
            user_bail!(
                "--low-level {}: no model.json there; train one with `nearmiss train-il`",
                d.display()
            );
        }
    }
    let mut config = HighLevelConfig {
        num_envs: args.num_envs,
        decision_steps: args.decision_steps,
        ..HighLevelConfig::default()
    };
    let p = &mut config.ppo;
    p.total_timesteps = args.timesteps;
    p.seed = nearmiss_scenarios::seeds::SeedPlan::new(args.seed).seed(
        nearmiss_scenarios::seeds::Purpose::Ppo,
        scenario.name(),
        0,
    );
    p.num_steps = args.num_steps;
    p.learning_rate = args.learning_rate;
    p.ent_coef = args.ent_coef;
    p.reward_scale = args.reward_scale;
    let updates = (args.timesteps / (args.num_envs * args.num_steps) as u64).max(1);
    let bar = crate::progress::bar(
        updates,
        "train-high-level [{bar:30}] update {pos}/{len} · {msg} · {elapsed}",
        args.quiet,
    );
    let on_update = |u: &nearmiss_learn::ppo::UpdateLog| {
        bar.set_position(u.update as u64);
        bar.set_message(format!(
            "return {:.2} · entropy {:.3} · {:.0} steps/s",
            u.episodic_return, u.entropy, u.steps_per_second
        ));
    };
    // A camera network's modes: the policy reads its features (the paper's CARLA networks).
    let result = match args.low_level.as_deref() {
        Some(d) if is_camera_model(d) => {
            train_camera_high_level(&scenario, d, &args.out, &config, args.resume, on_update)
        }
        low => train_high_level(&scenario, low, &args.out, &config, args.resume, on_update),
    };
    bar.finish_and_clear();
    let m = result?;
    println!(
        "{} · H-ReIL high-level policy{} over {} · {} high-level steps in {:.1} s ({:.0} steps/s)",
        m.scenario,
        if m.input == HighLevelInput::CameraFeatures {
            " on camera features"
        } else {
            ""
        },
        m.low_level.dir.as_deref().unwrap_or("the experts"),
        m.timesteps,
        m.seconds,
        m.timesteps as f64 / m.seconds.max(1e-9)
    );
    println!("  wrote {}", args.out.join("model.json").display());
    Ok(())
}

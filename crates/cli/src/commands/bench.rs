//! `nearmiss bench …`: throughput measurements printed as a table or one JSON object.

use anyhow::Result;
use nearmiss_scenarios::{run_episode, Env, Scenario, SettingChoice};
use nearmiss_sim::bench::BenchWorld;
use nearmiss_sim::geometry::{parry_bridge, Shape};
use rayon::prelude::*;
use serde_json::json;
use std::hint::black_box;
use std::sync::Arc;
use std::time::Instant;

/// What to measure.
#[derive(clap::Subcommand)]
pub enum Bench {
    /// The simulator alone: two cars on Halting Car's road, each step = tick both cars and check
    /// the ego against the other car and both buildings.
    Sim(SimArgs),
    /// The full environment with an expert driving: dynamics, ado policy, observation with
    /// noise and occlusion, collision checks, episode resets.
    Env(EnvArgs),
    /// Imitation training (samples/s) and network inference (batch 256, batch 1).
    Learn(LearnArgs),
    /// H-ReIL's PPO training: high-level environment steps per second, rollouts and
    /// learning included (python/bench_ppo.py measures stable-baselines3's PPO on the same
    /// environment in the same run for a ratio).
    Ppo(PpoArgs),
    /// Camera observations: Cross Traffic's front detection camera (render, detect, draw),
    /// Merge's three RGB cameras, and env steps with and without cameras.
    Camera(crate::commands::bench_camera::CameraArgs),
    /// A whole camera policy step on one core (render, detect, encode, branch, env step), and
    /// the camera network on every CPU backend compiled in.
    CameraPolicy(crate::commands::bench_camera_policy::CameraPolicyArgs),
    /// The web app on loopback: the drive page's step round trip (Merge, and merge-camera with
    /// three RGB cameras) and the survey under N participants at once.
    Serve(ServeArgs),
}

/// Flags of `nearmiss bench serve`.
#[derive(clap::Args)]
pub struct ServeArgs {
    /// Drive-loop steps per scenario.
    #[arg(long, default_value_t = 2000)]
    drive_steps: usize,
    /// Survey participants at once.
    #[arg(long, default_value_t = 200)]
    participants: usize,
    /// Seconds between one participant's answers (people take tens of seconds per clip).
    #[arg(long, default_value_t = 1.0)]
    think: f64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

fn bench_serve(args: ServeArgs) -> Result<()> {
    if !(args.think.is_finite() && (0.0..=60.0).contains(&args.think)) {
        crate::user_bail!("--think must be between 0 and 60 seconds");
    }
    let config = nearmiss_serve::bench::BenchConfig {
        drive_steps: args.drive_steps.max(1),
        participants: args.participants.clamp(1, 10_000),
        think: std::time::Duration::from_secs_f64(args.think),
    };
    let work = std::env::temp_dir().join(format!("nearmiss-bench-serve-{}", std::process::id()));
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let r = runtime.block_on(nearmiss_serve::bench::run(&config, &work))?;
    if args.json {
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    for d in &r.drive {
        println!(
            "drive {} ({} cameras): round trip p50 {:.2} ms, p99 {:.2} ms; server step p50 {:.3} ms, p99 {:.3} ms; {:.0} frames/s",
            d.scenario, d.cameras, d.round_trip.p50_ms, d.round_trip.p99_ms, d.server_step.p50_ms, d.server_step.p99_ms, d.frames_per_second
        );
    }
    let s = &r.survey;
    println!(
        "survey: {} participants × {} items, {} requests, {} errors in {:.1} s; all p50 {:.2} ms, p99 {:.2} ms; answers p50 {:.2} ms, p99 {:.2} ms",
        s.participants, s.items, s.requests, s.errors, s.seconds, s.all.p50_ms, s.all.p99_ms, s.answers.p50_ms, s.answers.p99_ms
    );
    Ok(())
}

/// Flags of `nearmiss bench ppo`.
#[derive(clap::Args)]
pub struct PpoArgs {
    /// A built-in scenario name or a scenario file.
    #[arg(long, default_value = "halting-car")]
    scenario: String,
    /// Switch between the learned modes of this model (default: the rule-based experts).
    #[arg(long)]
    low_level: Option<std::path::PathBuf>,
    /// High-level steps to train for.
    #[arg(long, default_value_t = 200_000, value_parser = crate::bounds::timesteps)]
    timesteps: u64,
    /// Train this many times (the same work each time) and report the median: one training
    /// takes about a second, and a machine's speed drifts more than that.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=100))]
    repeats: u32,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

/// Flags of `nearmiss bench learn`.
#[derive(clap::Args)]
pub struct LearnArgs {
    /// Observation width of the synthetic data.
    #[arg(long, default_value_t = 10, value_parser = crate::bounds::hidden_width)]
    inputs: usize,
    /// Training samples.
    #[arg(long, default_value_t = 200_000, value_parser = crate::bounds::bench_samples)]
    samples: usize,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

/// Flags of `nearmiss bench env`.
#[derive(clap::Args)]
pub struct EnvArgs {
    /// A built-in scenario name or a scenario file.
    #[arg(long, default_value = "halting-car")]
    scenario: String,
    /// The expert mode that drives.
    #[arg(long, default_value = "aggressive")]
    mode: String,
    /// Steps per measurement.
    #[arg(long, default_value_t = 5_000_000, value_parser = crate::bounds::bench_steps)]
    steps: u64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

/// Flags of `nearmiss bench sim`.
#[derive(clap::Args)]
pub struct SimArgs {
    /// Steps per measurement.
    #[arg(long, default_value_t = 20_000_000, value_parser = crate::bounds::bench_steps)]
    steps: u64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

/// Runs the benchmark.
pub fn run(bench: Bench) -> Result<()> {
    match bench {
        Bench::Sim(args) => sim(args),
        Bench::Env(args) => env(args),
        Bench::Learn(args) => learn(args),
        Bench::Ppo(args) => ppo(args),
        Bench::Serve(a) => bench_serve(a),
        Bench::Camera(args) => crate::commands::bench_camera::run(args),
        Bench::CameraPolicy(args) => crate::commands::bench_camera_policy::run(args),
    }
}

/// Steps per second of `step` over `steps` steps on one thread.
fn rate(steps: u64, mut step: impl FnMut() -> bool) -> f64 {
    let start = Instant::now();
    let mut hits = 0u64;
    for _ in 0..steps {
        hits += step() as u64;
    }
    black_box(hits);
    steps as f64 / start.elapsed().as_secs_f64()
}

fn sim(args: SimArgs) -> Result<()> {
    let steps = args.steps.max(1000);
    // Warm up caches and the CPU's frequency once.
    let mut warm = BenchWorld::halting_car(0.0);
    rate(steps / 10, || warm.step());

    let mut world = BenchWorld::halting_car(0.0);
    let one = rate(steps, || world.step());

    let mut weaving = BenchWorld::halting_car_weaving(0.0);
    let one_weaving = rate(steps, || weaving.step());

    // The same step with parry's general collision test instead of our box–box test: the
    // reason the specialised test exists.
    let mut parry_world = BenchWorld::halting_car(0.0);
    let one_parry = rate(steps / 4, || {
        parry_world.world.tick();
        let w = &parry_world.world;
        let ego = w.get(parry_world.ego).shape();
        [
            parry_world.lead,
            parry_world.buildings[0],
            parry_world.buildings[1],
        ]
        .iter()
        .fold(false, |hit, &id| match (ego, w.get(id).shape()) {
            (Shape::Box(a), Shape::Box(b)) => hit | parry_bridge::boxes_intersect(&a, &b),
            _ => hit,
        })
    });

    // Many independent worlds over all cores: one world per chunk of steps.
    let threads = rayon::current_num_threads();
    let worlds = (threads * 8) as u64;
    let per_world = steps / worlds;
    let start = Instant::now();
    let hits: u64 = (0..worlds)
        .into_par_iter()
        .map(|i| {
            let mut w = BenchWorld::halting_car(i as f64 * 0.01);
            (0..per_world).map(|_| w.step() as u64).sum::<u64>()
        })
        .sum();
    black_box(hits);
    let all = (per_world * worlds) as f64 / start.elapsed().as_secs_f64();

    if args.json {
        let out = json!({
            "benchmark": "sim",
            "world": "halting-car road: 2 cars, 2 buildings; step = tick + 3 collision checks",
            "steps": steps,
            "threads": threads,
            "steps_per_sec_1thread": one.round(),
            "steps_per_sec_all_threads": all.round(),
            "steps_per_sec_1thread_steering": one_weaving.round(),
            "steps_per_sec_1thread_parry_collisions": one_parry.round(),
            "speedup_specialised_vs_parry": one / one_parry,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!("nearmiss bench sim — {steps} steps per measurement, {threads} threads");
        println!("  one world, one thread        {:>14.0} steps/s", one);
        println!(
            "  one world, steering every tick{:>13.0} steps/s",
            one_weaving
        );
        println!("  one world, parry collisions  {:>14.0} steps/s", one_parry);
        println!("  {worlds} worlds, all threads     {:>14.0} steps/s", all);
    }
    Ok(())
}

/// Steps an environment under `policy` for at least `steps` steps, resetting between episodes;
/// returns the steps taken.
fn drive(scenario: &Arc<Scenario>, mode: usize, first_episode: u64, steps: u64) -> u64 {
    let mut env = Env::new(Arc::clone(scenario), SettingChoice::Mixed);
    let mut policy = scenario.expert(mode);
    let mut done = 0u64;
    let mut episode = first_episode;
    while done < steps {
        let s =
            run_episode(&mut env, &mut policy, 0, episode, |_| {}).expect("finite expert actions");
        done += s.steps as u64;
        episode += 1;
    }
    done
}

fn env(args: EnvArgs) -> Result<()> {
    let scenario = crate::commands::run::load_scenario(&args.scenario)?;
    let Some(mode) = scenario.spec.mode_index(&args.mode) else {
        crate::user_bail!(
            "unknown mode {:?}; the scenario's modes are {}",
            args.mode,
            scenario.spec.mode_names().join(", ")
        );
    };
    let steps = args.steps.max(10_000);
    drive(&scenario, mode, 1_000_000, steps / 10);
    let start = Instant::now();
    let done = drive(&scenario, mode, 0, steps);
    let one = done as f64 / start.elapsed().as_secs_f64();

    let threads = rayon::current_num_threads();
    let workers = (threads * 4) as u64;
    let start = Instant::now();
    let done: u64 = (0..workers)
        .into_par_iter()
        .map(|w| drive(&scenario, mode, w * 1_000_000, steps / workers))
        .sum();
    let all = done as f64 / start.elapsed().as_secs_f64();
    if args.json {
        let out = json!({
            "benchmark": "env",
            "scenario": scenario.name(),
            "mode": args.mode,
            "steps": steps,
            "threads": threads,
            "steps_per_sec_1thread": one.round(),
            "steps_per_sec_all_threads": all.round(),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "nearmiss bench env — {} with the {} expert, {steps} steps, {threads} threads",
            scenario.name(),
            args.mode
        );
        println!("  one env, one thread   {:>12.0} steps/s", one);
        println!("  all threads           {:>12.0} steps/s", all);
    }
    Ok(())
}

fn learn(args: LearnArgs) -> Result<()> {
    let m = nearmiss_learn::bench::measure(args.inputs.max(1), args.samples.max(1000));
    if args.json {
        println!("{}", serde_json::to_string_pretty(&m)?);
    } else {
        println!("nearmiss bench learn — {} inputs, default network (128 trunk, 64 per branch, 2 branches)", m.inputs);
        println!(
            "  training             {:>10.0} samples/s ({:.0} µs per Adam step at batch 256)",
            m.train_samples_per_sec, m.train_step_us
        );
        println!(
            "  burn autodiff        {:>10.0} samples/s (the baseline, same run; {:.1}× faster)",
            m.burn_train_samples_per_sec, m.train_speedup
        );
        println!("  burn forward, 256    {:>10.1} µs", m.burn_forward_256_us);
        println!("  fast forward, 256    {:>10.1} µs", m.fast_forward_256_us);
        println!("  fast forward, 1      {:>10.3} µs", m.fast_forward_1_us);
        println!(
            "  batched forward, 256 {:>10.1} µs",
            m.batched_forward_256_us
        );
    }
    Ok(())
}

fn ppo(args: PpoArgs) -> Result<()> {
    use nearmiss_hreil::high_level_policy::{train_high_level, HighLevelConfig};
    let scenario = crate::commands::run::load_scenario(&args.scenario)?;
    let mut config = HighLevelConfig::default();
    config.ppo.total_timesteps = args.timesteps.max(2048);
    let dir = std::env::temp_dir().join(format!("nearmiss-bench-ppo-{}", std::process::id()));
    let (mut rates, mut seconds_each) = (Vec::new(), Vec::new());
    let mut trained = None;
    for _ in 0..args.repeats {
        let start = Instant::now();
        let result = train_high_level(
            &scenario,
            args.low_level.as_deref(),
            &dir,
            &config,
            false,
            |_| {},
        );
        let seconds = start.elapsed().as_secs_f64();
        let _ = std::fs::remove_dir_all(&dir);
        let model = result?;
        rates.push(model.timesteps as f64 / seconds);
        seconds_each.push(seconds);
        trained = Some(model);
    }
    let model = trained.expect("at least one repeat");
    let mut sorted = rates.clone();
    sorted.sort_by(f64::total_cmp);
    let rate = sorted[sorted.len() / 2];
    let seconds = seconds_each.iter().sum::<f64>();
    if args.json {
        let out = json!({
            "benchmark": "ppo",
            "scenario": scenario.name(),
            "modes": if args.low_level.is_some() { "learned" } else { "experts" },
            "timesteps": model.timesteps,
            "num_envs": config.num_envs,
            "decision_steps": model.decision_steps,
            "threads": rayon::current_num_threads(),
            "repeats": args.repeats,
            "seconds": seconds,
            "steps_per_sec": rate.round(),
            "steps_per_sec_each": rates.iter().map(|r| r.round()).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "nearmiss bench ppo — {} over the {}, {} high-level steps (t_s = {}), {} envs",
            scenario.name(),
            if args.low_level.is_some() {
                "learned modes"
            } else {
                "experts"
            },
            model.timesteps,
            model.decision_steps,
            config.num_envs
        );
        println!(
            "  wall time             {seconds:>12.2} s ({} trainings)",
            args.repeats
        );
        println!("  training              {rate:>12.0} high-level steps/s (median)");
        let each: Vec<String> = rates.iter().map(|r| format!("{r:.0}")).collect();
        println!("  each training         {}", each.join(", "));
    }
    Ok(())
}

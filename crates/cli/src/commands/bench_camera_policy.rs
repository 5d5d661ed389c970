//! `nearmiss bench camera-policy`: a whole camera policy step (render, detect, encode, branch,
//! and the environment's own step) on one core, PPO training the high level on the features,
//! and the camera network alone on every CPU backend compiled in (burn's Flex always; NdArray
//! with the `ndarray` feature) beside the hand-written pass the trainer and the policies use,
//! on the same shapes in the same run.
//!
//! Workload: Cross Traffic's front detection camera (84×84×1) and Merge's three RGB cameras
//! (84×84×3 each), the default layers (docs/camera.md), random weights: the cost of a forward
//! pass does not depend on the weights.

use anyhow::Result;
use nearmiss_hreil::camera_high_level::feature_vec_env;
use nearmiss_hreil::camera_model::CameraModel;
use nearmiss_learn::bench::{camera_network, hand_written_camera_network, CameraNetworkBench};
use nearmiss_learn::camera_imitation::CameraLayers;
use nearmiss_learn::ppo::{self, PpoCheckpointing, PpoConfig};
use nearmiss_scenarios::rng::{episode_rng, Process};
use nearmiss_scenarios::{Env, Policy, Scenario, SettingChoice};
use serde_json::json;
use std::sync::Arc;
use std::time::Instant;

/// Flags of `nearmiss bench camera-policy`.
#[derive(clap::Args)]
pub struct CameraPolicyArgs {
    /// Policy steps per scenario.
    #[arg(long, default_value_t = 4000, value_parser = crate::bounds::bench_steps)]
    steps: u64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

/// Steps per second of `scenario`'s environment driven by its camera model's timid branch.
fn policy_rate(scenario: &Arc<Scenario>, model: &CameraModel, steps: u64) -> f64 {
    let mut env = Env::new(Arc::clone(scenario), SettingChoice::Mixed);
    let mut policy = model.branch_policy(scenario.mode_count() - 1);
    let mut rng = episode_rng(0, scenario.name(), 0, Process::Policy);
    let (mut done, mut episode) = (0u64, 0u64);
    let start = Instant::now();
    while done < steps {
        env.reset_episode(0, episode);
        episode += 1;
        loop {
            let u = policy.act(env.observation(), &mut rng);
            done += 1;
            match env.step(u) {
                Ok(o) if !(o.terminated || o.truncated) && done < steps => {}
                _ => break,
            }
        }
    }
    done as f64 / start.elapsed().as_secs_f64()
}

/// High-level steps per second of PPO training H-ReIL's high level on `model`'s features
/// (rollouts through the features, one encoder pass per low-level step, and the updates):
/// two copies, rollouts of 32, `updates` updates.
fn high_level_training_rate(
    scenario: &Arc<Scenario>,
    model: &CameraModel,
    updates: u64,
) -> Result<f64> {
    let mut env = feature_vec_env(
        scenario,
        SettingChoice::Mixed,
        model,
        scenario.spec.decision_steps,
        2,
    );
    let config = PpoConfig {
        num_steps: 32,
        total_timesteps: 64 * updates,
        ..PpoConfig::default()
    };
    let none = PpoCheckpointing {
        dir: None,
        resume: false,
        every: 0,
        provenance: None,
    };
    let start = Instant::now();
    let trained = ppo::train(&mut env, &config, none, |_| {})?;
    let steps = trained.log.last().map_or(0, |u| u.global_step);
    Ok(steps as f64 / start.elapsed().as_secs_f64())
}

/// Microseconds of one call of `f`, averaged over `reps`.
fn micros(reps: u32, mut f: impl FnMut()) -> f64 {
    f();
    let start = Instant::now();
    for _ in 0..reps {
        f();
    }
    start.elapsed().as_secs_f64() * 1e6 / f64::from(reps)
}

/// Runs the benchmark.
pub fn run(args: CameraPolicyArgs) -> Result<()> {
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let layers = CameraLayers::default();
    let mut rows = Vec::new();
    for name in ["cross-traffic-camera", "merge-camera"] {
        let scenario = Arc::new(Scenario::load(name)?);
        let model = CameraModel::untrained(&scenario, &layers, 1)?;
        let hl_rate =
            one.install(|| high_level_training_rate(&scenario, &model, (args.steps / 320).max(1)))?;
        let (rate, encode_us, branch_us) = one.install(|| {
            let mut env = Env::new(Arc::clone(&scenario), SettingChoice::Mixed);
            env.reset_episode(0, 0);
            let obs = env.observation().clone();
            let encode = micros(200, || {
                std::hint::black_box(model.features(&obs));
            });
            let f = model.features(&obs);
            let branch = micros(200, || {
                std::hint::black_box(model.action(&f, 0));
            });
            (policy_rate(&scenario, &model, args.steps), encode, branch)
        });
        let mut backends: Vec<CameraNetworkBench> = Vec::new();
        one.install(|| {
            backends.push(camera_network(
                &model.card.shape,
                "flex",
                &nearmiss_learn::default_device(),
            ));
            #[cfg(feature = "ndarray")]
            #[allow(deprecated)]
            backends.push(camera_network(
                &model.card.shape,
                "ndarray",
                &burn::prelude::Device::ndarray(),
            ));
            backends.push(hand_written_camera_network(
                &model.card.shape,
                "hand-written",
            ));
        });
        let two = rayon::ThreadPoolBuilder::new().num_threads(2).build()?;
        backends.push(
            two.install(|| {
                hand_written_camera_network(&model.card.shape, "hand-written, 2 threads")
            }),
        );
        rows.push((name, rate, encode_us, branch_us, hl_rate, backends));
    }
    if args.json {
        let out = json!({
            "benchmark": "camera-policy",
            "threads": 1,
            "layers": format!("{:?}", layers.convs),
            "scenarios": rows.iter().map(|(name, rate, enc, br, hl, backends)| json!({
                "scenario": name,
                "policy_steps_per_sec": rate,
                "high_level_training_steps_per_sec": hl,
                "encode_us": enc,
                "branch_us": br,
                "network": backends,
            })).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!("camera policy steps on one thread (render, detect, encode, branch, env step)");
        for (name, rate, enc, br, hl, backends) in &rows {
            println!("{name}: {rate:.0} policy steps/s · encode {enc:.0} µs · branch {br:.0} µs");
            println!(
                "  PPO on the features: {hl:.0} high-level steps/s (t_s low-level steps each)"
            );
            for b in backends {
                println!(
                    "  {}: features of 1 {:.0} µs · forward of 256 {:.0} µs · training {:.0} samples/s (minibatches of 256; {:.0} at 64)",
                    b.device, b.features_1_us, b.forward_256_us, b.train_samples_per_sec, b.train_64_samples_per_sec
                );
            }
        }
    }
    Ok(())
}

//! `nearmiss train-il`: the low-level imitation networks from demonstrations.

use crate::commands::run::load_scenario;
use crate::user_bail;
use anyhow::Result;
use nearmiss_learn::camera_imitation::CameraLayers;
use nearmiss_learn::{Progress, TrainConfig};
use nearmiss_study::imitation::{train_camera_low_level, train_low_level};
use std::path::PathBuf;

/// Flags of `nearmiss train-il`.
#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  nearmiss collect --scenario halting-car --mode aggressive --episodes 10000 --out agg.parquet\n  nearmiss collect --scenario halting-car --mode timid --episodes 10000 --out tim.parquet\n  nearmiss train-il --scenario halting-car --data agg.parquet --data tim.parquet --out models/coil\n  nearmiss train-il --scenario halting-car --data agg.parquet --data tim.parquet --out models/il --plain\n  nearmiss run --scenario halting-car --policy mode:models/coil:timid --episodes 1000"
)]
pub struct Args {
    /// A built-in scenario name or a scenario file.
    #[arg(long)]
    scenario: String,
    /// Demonstration files (`nearmiss collect`), one per mode or several.
    #[arg(long, required = true)]
    data: Vec<PathBuf>,
    /// Output directory (model.safetensors, model.json, training.csv, checkpoints/).
    #[arg(long)]
    out: PathBuf,
    /// Train the plain IL baseline (one unbranched network on all the data).
    #[arg(long)]
    plain: bool,
    /// Train the camera network (a convolutional encoder per camera and a dense encoder of the
    /// state, as in the paper's CARLA experiments) instead of the state network; the scenario
    /// must have cameras (e.g. cross-traffic-camera).
    #[arg(long)]
    camera: bool,
    /// Upper bound on epochs (early stopping may end sooner; at most 100,000).
    #[arg(long, value_parser = crate::bounds::epochs)]
    epochs: Option<usize>,
    /// Seed of initialisation, split and shuffling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Continue from the checkpoint in OUT/checkpoints (same flags; --epochs may grow).
    #[arg(long)]
    resume: bool,
    /// Training samples per epoch.
    #[arg(long, value_parser = crate::bounds::samples_per_epoch)]
    samples_per_epoch: Option<usize>,
    /// Minibatch size (at most 65,536).
    #[arg(long, value_parser = crate::bounds::batch_size)]
    batch_size: Option<usize>,
    /// Adam learning rate.
    #[arg(long, value_parser = crate::bounds::learning_rate)]
    learning_rate: Option<f64>,
    /// Width of the shared hidden layer (at most 4,096).
    #[arg(long, value_parser = crate::bounds::hidden_width)]
    trunk_hidden: Option<usize>,
    /// Width of each branch's hidden layer (at most 4,096).
    #[arg(long, value_parser = crate::bounds::hidden_width)]
    branch_hidden: Option<usize>,
    /// Epochs without improvement before stopping.
    #[arg(long, value_parser = crate::bounds::patience)]
    patience: Option<usize>,
    /// Measure each action component's error in half-ranges of its bounds (steering counts as
    /// much as acceleration); see docs/imitation.md for when it helps.
    #[arg(long)]
    range_weighted_loss: bool,
    /// Weigh the steering and acceleration errors by these factors, e.g. `2,1`.
    #[arg(long, value_name = "STEER,ACCEL", value_delimiter = ',')]
    action_weights: Option<Vec<f32>>,
    /// Decay the learning rate along a half cosine to 0 at the last epoch (default: constant).
    #[arg(long)]
    cosine_lr: bool,
    /// Draw each keyframe (an episode's first step, and a step whose steering jumps by more
    /// than a tenth of its range) this many times as often as the other samples; see
    /// docs/imitation.md (Merge's aggressive decision).
    #[arg(long, value_parser = crate::bounds::keyframe_weight)]
    keyframe_weight: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let scenario = load_scenario(&args.scenario)?;
    let d = TrainConfig::default();
    let config = TrainConfig {
        max_epochs: args.epochs.unwrap_or(d.max_epochs),
        samples_per_epoch: args.samples_per_epoch.unwrap_or(d.samples_per_epoch),
        batch_size: args.batch_size.unwrap_or(d.batch_size),
        learning_rate: args.learning_rate.unwrap_or(d.learning_rate),
        trunk_hidden: args.trunk_hidden.unwrap_or(d.trunk_hidden),
        branch_hidden: args.branch_hidden.unwrap_or(d.branch_hidden),
        patience: args.patience.unwrap_or(d.patience),
        seed: args.seed,
        range_weighted_loss: args.range_weighted_loss,
        output_weights: args.action_weights.clone(),
        cosine_lr: args.cosine_lr,
        keyframe_weight: args.keyframe_weight.filter(|&w| w > 1),
        ..d
    };
    // The sizes and the learning rate are bounded by their parsers (crate::bounds).
    if let Some(w) = &config.output_weights {
        if w.len() != 2
            || w.iter()
                .any(|x| !(x.is_finite() && *x > 0.0 && *x <= 1000.0))
        {
            user_bail!("--action-weights expects two numbers STEER,ACCEL in (0, 1000], got {w:?}");
        }
    }
    for p in &args.data {
        if !p.exists() {
            user_bail!("--data {}: no such file", p.display());
        }
    }
    let bar = crate::progress::bar(
        config.max_epochs as u64,
        "training [{bar:30}] epoch {pos}/{len} · {msg} · {elapsed}",
        args.quiet,
    );
    let start = std::time::Instant::now();
    if args.camera {
        let progress = |p: Progress| match p {
            Progress::Batch(_, done, of, loss) => {
                bar.set_message(format!("batch {done}/{of} · loss {loss:.4}"))
            }
            Progress::Epoch(e, val) => {
                bar.set_position(e as u64);
                bar.println(format!("epoch {e}: validation L1 {val:.4}"));
            }
        };
        let result = train_camera_low_level(
            &scenario,
            &args.data,
            &args.out,
            args.plain,
            &config,
            &CameraLayers::default(),
            args.resume,
            progress,
        );
        bar.finish_and_clear();
        let s = result?;
        let c = &s.card;
        println!(
            "{} · {} camera network ({} cameras) · {} files · kept epoch {} of {}",
            c.scenario,
            c.kind,
            c.cameras.len(),
            c.data.len(),
            c.best_epoch,
            s.trained.log.len()
        );
        for (name, l1) in c.branches.iter().zip(&c.validation_l1) {
            println!("  validation L1 {name:12} {l1:.4}");
        }
        println!(
            "  {:.1} s · wrote {}/model.safetensors, model.json, training.csv",
            start.elapsed().as_secs_f64(),
            args.out.display()
        );
        return Ok(());
    }
    let result = train_low_level(
        &scenario,
        &args.data,
        &args.out,
        args.plain,
        &config,
        args.resume,
        |p| match p {
            Progress::Batch(_, done, of, loss) => {
                bar.set_message(format!("batch {done}/{of} · loss {loss:.4}"))
            }
            Progress::Epoch(e, val) => {
                bar.set_position(e as u64);
                bar.println(format!("epoch {e}: validation L1 {val:.4}"));
            }
        },
    );
    bar.finish_and_clear();
    let s = result?;
    let secs = start.elapsed().as_secs_f64();
    let c = &s.card;
    println!(
        "{} · {} network · {} samples from {} files",
        c.scenario,
        c.kind,
        s.samples,
        c.data.len()
    );
    println!(
        "  kept epoch {} of {} ({})",
        c.best_epoch,
        s.trained.log.len(),
        if c.stopped_early {
            "stopped early"
        } else {
            "epoch limit"
        }
    );
    for (name, l1) in c.branches.iter().zip(&c.validation_l1) {
        println!("  validation L1 {name:12} {l1:.4}");
    }
    let rate = s.trained.log.iter().map(|e| e.samples_per_sec).sum::<f64>()
        / s.trained.log.len().max(1) as f64;
    println!(
        "  {secs:.1} s, {rate:.0} samples/s · wrote {}/model.safetensors, model.json, training.csv",
        args.out.display()
    );
    Ok(())
}

//! `nearmiss render`: draws a scenario episode (or, without `--scenario`, the demo
//! intersection) to PNG, SVG or an animated GIF.

use crate::commands::run::{load_scenario, SettingArg};
use crate::output::write_atomically;
use crate::user_bail;
use anyhow::Result;
use nearmiss_scenarios::rng::{episode_rng, EpisodeKey, Process};
use nearmiss_scenarios::{Env, SettingChoice};
use nearmiss_sim::render::{render_png, render_svg, GifRecorder, RenderOptions};
use nearmiss_sim::{demo, World};
use std::path::PathBuf;
use std::sync::Arc;

/// Flags of `nearmiss render`.
#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  nearmiss render --out scene.png\n  nearmiss render --scenario unprotected-turn --steps 60 --out turn.png\n  nearmiss render --scenario merge --policy timid --setting difficult --steps 200 --out merge.gif"
)]
pub struct Args {
    /// Output file; the extension picks the format: .png, .svg or .gif (an animation).
    #[arg(long, short)]
    out: PathBuf,
    /// A built-in scenario name or a scenario file (default: the demo intersection).
    #[arg(long)]
    scenario: Option<String>,
    /// Who drives the ego in a scenario: a mode name, `random-mode` or `hand-switch`
    /// (default: the first mode).
    #[arg(long)]
    policy: Option<String>,
    /// Master seed of the episode (a scenario's episode 0 of this seed is drawn).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Which setting to draw.
    #[arg(long, value_enum, default_value = "mixed")]
    setting: SettingArg,
    /// Scale, pixels per metre.
    #[arg(long, default_value_t = 8.0, value_parser = crate::bounds::pixels_per_metre)]
    ppm: f64,
    /// Simulate this many steps first (fewer if the episode ends); for a GIF, every step is a
    /// frame (at most 20,000).
    #[arg(long, default_value_t = 0, value_parser = crate::bounds::render_steps)]
    steps: u32,
}

enum Format {
    Png,
    Svg,
    Gif,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let ext = args
        .out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let format = match ext.as_deref() {
        Some("png") => Format::Png,
        Some("svg") => Format::Svg,
        Some("gif") => Format::Gif,
        _ => user_bail!(
            "cannot tell the format of {}: use a .png, .svg or .gif extension",
            args.out.display()
        ),
    };
    nearmiss_output::check_writable(&args.out)?;
    if !(args.ppm.is_finite() && args.ppm > 0.0) {
        user_bail!("--ppm must be a positive number, got {}", args.ppm);
    }
    let opts = RenderOptions {
        pixels_per_metre: args.ppm,
        ..RenderOptions::default()
    };
    let mut gif = matches!(format, Format::Gif).then(|| {
        GifRecorder::new(
            RenderOptions {
                antialias: false,
                ..opts
            },
            10,
        )
    });
    let mut frame = |w: &World| -> Result<()> {
        if let Some(g) = gif.as_mut() {
            g.push(w)?;
        }
        Ok(())
    };
    let world = match &args.scenario {
        None => {
            let mut d = demo::cross_traffic();
            frame(&d.world)?;
            for _ in 0..args.steps {
                d.world.tick();
                frame(&d.world)?;
            }
            d.world
        }
        Some(name) => {
            let scenario = load_scenario(name)?;
            let policy_name = args
                .policy
                .clone()
                .unwrap_or_else(|| scenario.spec.modes[0].name.clone());
            let Some(mut policy) = scenario.named_policy(&policy_name) else {
                user_bail!(
                    "unknown policy {policy_name:?}; expected one of: {}",
                    scenario.policy_names().join(", ")
                );
            };
            let mut env = Env::new(Arc::clone(&scenario), SettingChoice::from(args.setting));
            env.reset(EpisodeKey::new(args.seed, scenario.name(), 0));
            let mut prng = episode_rng(args.seed, scenario.name(), 0, Process::Policy);
            policy.reset(&mut prng);
            frame(env.world())?;
            for _ in 0..args.steps {
                let action = policy.act(env.observation(), &mut prng);
                let out = env.step(action)?;
                frame(env.world())?;
                if out.terminated || out.truncated {
                    break;
                }
            }
            env.world().clone()
        }
    };
    let bytes = match format {
        Format::Gif => gif.take().expect("made for .gif").finish()?,
        Format::Png => render_png(&world, &opts)?,
        Format::Svg => render_svg(&world, &opts).into_bytes(),
    };
    write_atomically(&args.out, &bytes)?;
    eprintln!("wrote {} ({} bytes)", args.out.display(), bytes.len());
    Ok(())
}

//! `nearmiss render`: draws the demo world (Cross Traffic's intersection) to PNG, SVG or an
//! animated GIF. Scenario files arrive with the scenarios crate.

use crate::output::write_atomically;
use crate::user_bail;
use anyhow::Result;
use nearmiss_sim::demo;
use nearmiss_sim::render::{render_png, render_svg, GifRecorder, RenderOptions};
use std::path::PathBuf;

/// Flags of `nearmiss render`.
#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  nearmiss render --out scene.png\n  nearmiss render --out scene.svg --ppm 4\n  nearmiss render --out episode.gif --steps 80"
)]
pub struct Args {
    /// Output file; the extension picks the format: .png, .svg or .gif (an animation).
    #[arg(long, short)]
    out: PathBuf,
    /// Scale, pixels per metre.
    #[arg(long, default_value_t = 8.0)]
    ppm: f64,
    /// Simulate this many steps (0.1 s each) first; for a GIF, every step is a frame.
    #[arg(long, default_value_t = 0)]
    steps: u32,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let ext = args
        .out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let opts = RenderOptions {
        pixels_per_metre: args.ppm,
        ..RenderOptions::default()
    };
    if !(args.ppm.is_finite() && args.ppm > 0.0) {
        user_bail!("--ppm must be a positive number, got {}", args.ppm);
    }
    let mut d = demo::cross_traffic();
    let bytes = match ext.as_deref() {
        Some("gif") => {
            let mut gif = GifRecorder::new(
                RenderOptions {
                    antialias: false,
                    ..opts
                },
                10,
            );
            gif.push(&d.world).map_err(user_error)?;
            for _ in 0..args.steps {
                d.world.tick();
                gif.push(&d.world).map_err(user_error)?;
            }
            gif.finish()?
        }
        Some("png") | Some("svg") => {
            for _ in 0..args.steps {
                d.world.tick();
            }
            if ext.as_deref() == Some("png") {
                render_png(&d.world, &opts).map_err(user_error)?
            } else {
                render_svg(&d.world, &opts).into_bytes()
            }
        }
        _ => user_bail!(
            "cannot tell the format of {}: use a .png, .svg or .gif extension",
            args.out.display()
        ),
    };
    write_atomically(&args.out, &bytes)?;
    eprintln!("wrote {} ({} bytes)", args.out.display(), bytes.len());
    Ok(())
}

fn user_error(e: nearmiss_sim::render::RenderError) -> anyhow::Error {
    anyhow::Error::new(crate::error::UserError(e.to_string()))
}

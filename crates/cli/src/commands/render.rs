//! `nearmiss render`: draws a world to PNG or SVG (placeholder until the render module lands).

use anyhow::Result;
use std::path::PathBuf;

/// Flags of `nearmiss render`.
#[derive(clap::Args)]
pub struct Args {
    /// Output file; the extension picks the format (.png or .svg).
    #[arg(long, short)]
    out: PathBuf,
}

/// Runs the command.
pub fn run(_args: Args) -> Result<()> {
    anyhow::bail!("not yet")
}

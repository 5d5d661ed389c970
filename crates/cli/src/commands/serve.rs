//! `nearmiss serve`: the local web app (drive, replay, survey).

use anyhow::{Context, Result};
use nearmiss_serve::{Config, Server};
use std::io::Write;
use std::path::PathBuf;

/// Flags of `nearmiss serve`.
#[derive(clap::Args)]
#[command(
    after_help = "Pages:\n  /drive       drive a scenario by hand (arrow keys or WASD; a gamepad where the browser has one); each finished episode is a human demonstration in DIR/SCENARIO/MODE-PERSON.parquet\n  /replay      the recorded episodes of the --run directories, re-simulated step by step\n  /survey/ID   the user study of each --survey directory (nearmiss survey make); /results/ID its analysis\n\nIt listens on 127.0.0.1 only, unless --public; then the results and the export need the admin token printed at start.\n\nExamples:\n  nearmiss serve\n  nearmiss serve --run runs/quick --survey surveys/merge-5003\n  nearmiss serve --public --port 8080 --survey surveys/merge-5003"
)]
pub struct Args {
    /// The port (0: any free one; the URL printed at start says which).
    #[arg(long, default_value_t = 8077)]
    port: u16,
    /// Listen on every interface, for raters on other machines (the results then need the
    /// admin token printed at start).
    #[arg(long)]
    public: bool,
    /// Where the drive page's human demonstrations go.
    #[arg(long, default_value = "human-demonstrations")]
    demonstrations: PathBuf,
    /// Master seed of the episodes people drive.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// A scenario file to offer on the drive page beside the built-ins (repeatable).
    #[arg(long = "scenario")]
    scenarios: Vec<PathBuf>,
    /// A run directory (or recordings file) whose recorded episodes the replay page offers
    /// (repeatable).
    #[arg(long = "run")]
    runs: Vec<PathBuf>,
    /// A survey directory made by `nearmiss survey make` (repeatable).
    #[arg(long = "survey")]
    surveys: Vec<PathBuf>,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let config = Config {
        public: args.public,
        port: args.port,
        scenarios: args.scenarios,
        demonstrations: args.demonstrations,
        seed: args.seed,
        runs: args.runs,
        surveys: args.surveys,
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    runtime.block_on(async move {
        let server = Server::bind(&config).await?;
        let url = server.url();
        let mut out = std::io::stdout().lock();
        writeln!(out, "nearmiss serve: {url}")?;
        writeln!(out, "  drive:  {url}drive")?;
        writeln!(
            out,
            "  replay: {url}replay ({} recordings files)",
            server.state().replays_len()
        )?;
        for id in server.state().surveys().keys() {
            writeln!(
                out,
                "  survey: {url}survey/{id}   results: {url}results/{id}"
            )?;
        }
        if let Some(token) = server.state().admin_token() {
            writeln!(
                out,
                "  listening on every interface; admin token (results, export): {token}"
            )?;
        }
        writeln!(
            out,
            "  human demonstrations: {}",
            config.demonstrations.display()
        )?;
        out.flush()?;
        drop(out);
        let stop = async {
            let _ = tokio::signal::ctrl_c().await;
        };
        server.run(stop).await.context("serving")?;
        Ok(())
    })
}

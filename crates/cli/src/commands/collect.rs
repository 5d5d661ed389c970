//! `nearmiss collect`: expert demonstrations of one mode, streamed to Parquet.

use crate::commands::run::{load_scenario, SettingArg};
use crate::user_bail;
use anyhow::Result;
use nearmiss_demos::{collect, mode_index, CollectConfig, Driver};
use nearmiss_scenarios::SettingChoice;
use std::path::PathBuf;

/// Flags of `nearmiss collect`.
#[derive(clap::Args)]
#[command(
    after_help = "Writes one row per low-level step (episode, step, t, setting, every observation component \
as a named column, steer, accel, mode, mode_index, reward, terminated, truncated, collision, destination; \
for a scenario with cameras, such as cross-traffic-camera, also one binary column per camera holding the raw \
bytes of its image) and a JSON sidecar FILE.parquet.json (scenario, seed, mode, observation layout, action \
bounds, each camera's dtype, shape and spec, versions). Both are replaced atomically. Runs on all cores \
(RAYON_NUM_THREADS to limit); the file is the same for any thread count. Camera scenarios stream: memory \
stays bounded (about 80 MB of images) whatever the number of episodes.\n\nExamples:\n  nearmiss collect --scenario halting-car --mode aggressive --episodes 80000 --out data/aggressive.parquet\n  nearmiss collect --scenario merge --mode timid --episodes 1000 --setting difficult --out timid.parquet --seed 7\n  nearmiss collect --scenario merge-camera --mode timid --episodes 100 --out merge-camera-timid.parquet"
)]
pub struct Args {
    /// A built-in scenario name or a scenario file.
    #[arg(long)]
    pub scenario: String,
    /// The demonstrating mode: one of the scenario's mode names (`aggressive`, `timid`, …).
    #[arg(long)]
    pub mode: String,
    /// Number of episodes (at most 10,000,000).
    #[arg(long, default_value_t = 1000, value_parser = crate::bounds::episodes)]
    pub episodes: u64,
    /// The Parquet file to write (its sidecar is FILE.parquet.json next to it).
    #[arg(long, value_name = "FILE.parquet")]
    pub out: PathBuf,
    /// Master seed; episode k's draws derive from (seed, scenario, k), as in `nearmiss run`.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Which settings to sample.
    #[arg(long, value_enum, default_value = "mixed")]
    pub setting: SettingArg,
    /// Let this policy drive (e.g. `mode:DIR:timid`, a learned mode) while the --mode expert,
    /// fed the same observations, labels every step with its own action: the data of a DAgger
    /// iteration. `noisy:SD:MODE` (the expert with steering errors of SD radians) gives
    /// noise-injected demonstrations (DART); `noisy:SD,ACCEL_SD:MODE` also perturbs the
    /// acceleration by ACCEL_SD m/s². Train on it together with the expert's own
    /// demonstrations.
    #[arg(long, value_name = "POLICY")]
    pub driver: Option<String>,
    /// No progress bar and no summary.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let scenario = load_scenario(&args.scenario)?;
    let mode = mode_index(&scenario, &args.mode)?;
    if args.episodes == 0 {
        user_bail!("--episodes must be at least 1");
    }
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        if !dir.is_dir() {
            user_bail!(
                "--out {}: the directory {} does not exist",
                args.out.display(),
                dir.display()
            );
        }
    }
    if args.out.is_dir() {
        user_bail!(
            "--out {} is a directory; give a file name such as {}/demos.parquet",
            args.out.display(),
            args.out.display()
        );
    }
    let mut config = CollectConfig::new(mode, args.seed, args.episodes);
    config.setting = SettingChoice::from(args.setting);

    let bar = crate::progress::bar(
        args.episodes,
        "collecting [{bar:30}] {pos}/{len} episodes · {elapsed} · eta {eta}",
        args.quiet,
    );
    let start = std::time::Instant::now();
    let source = match &args.driver {
        Some(name) => Some(nearmiss_hreil::resolve(&scenario, name)?),
        None => None,
    };
    let make = || source.as_ref().expect("a driver").make();
    let driver = args.driver.as_ref().map(|name| Driver {
        name: name.clone(),
        make: &make,
    });
    let result = collect(&scenario, &config, driver.as_ref(), &args.out, &|n| {
        bar.inc(n)
    });
    bar.finish_and_clear();
    let summary = result?;
    let secs = start.elapsed().as_secs_f64();
    if !args.quiet {
        let s = &summary.sidecar;
        println!(
            "wrote {} and {}",
            summary.data_path.display(),
            summary.sidecar_path.display()
        );
        println!(
            "  {} · {} · seed {} · {} episodes · {} rows · {:.1} MB · {:.2} s · {:.0} episodes/s",
            s.scenario.name,
            s.mode,
            s.seed,
            s.episodes,
            s.rows,
            summary.bytes as f64 / 1e6,
            secs,
            s.episodes as f64 / secs.max(1e-9)
        );
    }
    Ok(())
}

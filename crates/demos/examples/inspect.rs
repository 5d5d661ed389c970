//! Reads a demonstrations file with `read_demos` (checking it against its sidecar) and prints
//! what it holds: `cargo run --release -p nearmiss-demos --example inspect -- FILE.parquet`.

use std::time::Instant;

fn main() {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: inspect FILE.parquet");
        std::process::exit(2);
    };
    let start = Instant::now();
    let demos = match nearmiss_demos::read_demos(path.as_ref()) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let secs = start.elapsed().as_secs_f64();
    let s = &demos.sidecar;
    println!(
        "{path}: {} · {} · seed {} · {} episodes · {} rows · read in {secs:.2} s",
        s.scenario.name,
        s.mode,
        s.seed,
        s.episodes,
        demos.rows()
    );
    let d = demos.obs_dim();
    for (j, name) in s.observation.components.iter().enumerate() {
        let (lo, hi, sum) = (0..demos.rows())
            .map(|r| demos.observations[r * d + j])
            .fold(
                (f32::INFINITY, f32::NEG_INFINITY, 0.0f64),
                |(lo, hi, s), v| (lo.min(v), hi.max(v), s + v as f64),
            );
        println!(
            "  {name:<14} min {lo:>10.3}  mean {:>10.3}  max {hi:>10.3}",
            sum / demos.rows().max(1) as f64
        );
    }
}

//! Whether a change to the simulator keeps every number: `cargo run --release -p
//! nearmiss-scenarios --example vec_hash -- [SCENARIO] [STEPS] [THREADS]` steps 1,024 copies
//! (mixed settings, master seed 0) with uniform random actions drawn from a fixed seed and prints
//! a hash (`rng::hash_words`) of the bits of every observation of every step, the hash after every 100th
//! step (to find where two builds part), and the steps per second on `THREADS` threads (a
//! `SpinPool`, as the Python vector env steps them). Build it before and after a change and
//! compare the lines.
use nearmiss_parallel::SpinPool;
use nearmiss_scenarios::rng::hash_words;
use nearmiss_scenarios::{Scenario, SettingChoice, VecEnv};
use nearmiss_sim::Control;
use rand::{RngExt, SeedableRng};
use std::sync::Arc;

const COPIES: usize = 1024;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map_or("cross-traffic", String::as_str);
    let steps: usize = args.get(2).map_or(Ok(2000), |s| s.parse())?;
    let threads: usize = args.get(3).map_or(Ok(1), |s| s.parse())?;
    let scenario = Arc::new(Scenario::load(name)?);
    let b = scenario.spec.action;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let batches: Vec<Vec<Control>> = (0..64)
        .map(|_| {
            (0..COPIES)
                .map(|_| {
                    Control::new(
                        rng.random_range(b.steering.lo..=b.steering.hi),
                        rng.random_range(b.acceleration.lo..=b.acceleration.hi),
                    )
                })
                .collect()
        })
        .collect();
    let mut env = VecEnv::new(scenario, SettingChoice::Mixed, COPIES);
    env.reset(0);
    let mut pool = SpinPool::new(threads.max(1));
    let mut hash = 0u64;
    let mut words = Vec::new();
    let mut every_100 = Vec::new();
    let start = std::time::Instant::now();
    for k in 0..steps {
        let obs = env.step_on(&batches[k % batches.len()], &mut pool)?;
        words.clear();
        words.push(hash);
        words.extend(obs.iter().map(|v| u64::from(v.to_bits())));
        hash = hash_words(&words);
        if k % 100 == 99 {
            every_100.push(format!("{hash:016x}"));
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    println!("{name}: hash {hash:016x} after {steps} steps × {COPIES} copies");
    println!("every 100 steps: {}", every_100.join(" "));
    println!(
        "{:.3} M steps/s on {threads} thread(s), hashing included",
        (steps * COPIES) as f64 / seconds / 1e6
    );
    Ok(())
}

//! Traces a policy's episodes next to a shadow expert that sees the same observations (the
//! labels DAgger would collect): `cargo run --release -p nearmiss-hreil --example trace --
//! SCENARIO POLICY SHADOW_MODE SEED EPISODES [EPISODE_TO_DUMP|all]`. Prints one line per
//! episode and, for the dumped episode (or all of them), one CSV row per step: t, the observation, the applied steering
//! and acceleration, the shadow expert's, and the ego's true x (observed or not).
use nearmiss_scenarios::episode::run_episode;
use nearmiss_scenarios::{Env, Policy, Scenario, SettingChoice};
use std::sync::Arc;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let scenario = Arc::new(Scenario::load(&a[1]).expect("scenario"));
    let source = nearmiss_hreil::resolve(&scenario, &a[2]).expect("policy");
    let shadow_mode = (0..scenario.mode_count())
        .find(|&i| scenario.expert(i).mode_name() == a[3])
        .expect("mode");
    let seed: u64 = a[4].parse().unwrap();
    let n: u64 = a[5].parse().unwrap();
    // An episode index, or `all`.
    let dump_all = a.get(6).is_some_and(|s| s == "all");
    let dump: Option<u64> = a.get(6).filter(|_| !dump_all).map(|s| s.parse().unwrap());
    let mut env = Env::new(Arc::clone(&scenario), SettingChoice::Mixed);
    for ep in 0..n {
        let mut policy = source.make();
        let mut shadow = scenario.expert(shadow_mode);
        let mut srng = nearmiss_scenarios::rng::episode_rng(
            seed,
            "shadow",
            ep,
            nearmiss_scenarios::rng::Process::Policy,
        );
        shadow.reset(&mut srng);
        let mut rows = Vec::new();
        let s = run_episode(&mut env, &mut *policy, seed, ep, |rec| {
            let label = shadow.act(rec.observation, &mut srng);
            if dump_all || dump == Some(ep) {
                let v: Vec<String> = rec
                    .observation
                    .values
                    .iter()
                    .map(|x| format!("{x:.2}"))
                    .collect();
                rows.push(format!(
                    "{:.1},{},{:.3},{:.2},{:.3},{:.2},{:.3}",
                    rec.observation.t,
                    v.join(","),
                    rec.outcome.info.applied.steering,
                    rec.outcome.info.applied.acceleration,
                    label.steering,
                    label.acceleration,
                    rec.observation.ego.position.x
                ));
            }
        })
        .unwrap();
        println!(
            "ep {ep} {:?} collision {} destination {} t {:.1}",
            s.setting, s.collision, s.destination, s.time
        );
        for r in rows {
            println!("{r}");
        }
    }
}

//! The low-level environment: its contract, determinism and termination.

use nearmiss_scenarios::rng::EpisodeKey;
use nearmiss_scenarios::{
    run_episode, run_episodes, Env, EnvError, Scenario, Setting, SettingChoice, BUILTIN,
};
use nearmiss_sim::Control;
use std::sync::Arc;

fn scenario(name: &str) -> Arc<Scenario> {
    Arc::new(Scenario::builtin(name).unwrap().unwrap())
}

#[test]
fn reset_is_reproducible_and_seeds_differ() {
    let s = scenario("cross-traffic");
    let mut a = Env::new(Arc::clone(&s), SettingChoice::Mixed);
    let mut b = Env::new(Arc::clone(&s), SettingChoice::Mixed);
    let oa = a.reset(EpisodeKey::new(1, "cross-traffic", 4)).clone();
    let ob = b.reset(EpisodeKey::new(1, "cross-traffic", 4)).clone();
    assert_eq!(oa, ob);
    let oc = b.reset(EpisodeKey::new(1, "cross-traffic", 5)).clone();
    assert_ne!(oa.values, oc.values);
    assert_eq!(oa.values.len(), s.layout.len());
}

#[test]
fn nan_actions_are_errors_and_actions_are_clipped() {
    let s = scenario("halting-car");
    let mut env = Env::new(Arc::clone(&s), SettingChoice::Easy);
    assert_eq!(env.step(Control::new(0.0, 0.0)), Err(EnvError::EpisodeOver));
    env.reset(EpisodeKey::new(0, "halting-car", 0));
    assert!(matches!(
        env.step(Control::new(0.0, f64::NAN)),
        Err(EnvError::NanAction { .. })
    ));
    let v0 = env.info().ego.speed;
    env.step(Control::new(0.0, 100.0)).unwrap();
    let dv = env.info().ego.speed - v0;
    assert!(
        (dv - (2.0 - 0.06) * 0.1).abs() < 1e-9,
        "clipped to the 2 m/s² bound: {dv}"
    );
}

#[test]
fn episodes_end_in_exactly_one_way() {
    for (name, _) in BUILTIN {
        let s = scenario(name);
        for mode in 0..s.mode_count() {
            let make = || s.expert(mode);
            for e in run_episodes(&s, make, SettingChoice::Mixed, 3, 200).unwrap() {
                let ways = [e.collision, e.destination, e.off_map, e.truncated];
                assert_eq!(ways.iter().filter(|&&w| w).count(), 1, "{name}: {e:?}");
                if e.setting == Setting::Easy {
                    assert!(!e.collision, "{name}: collision in the easy setting: {e:?}");
                }
            }
        }
    }
}

#[test]
fn info_and_rewards_follow_the_file() {
    let s = scenario("halting-car");
    let mut env = Env::new(Arc::clone(&s), SettingChoice::Difficult);
    let mut policy = s.expert(0);
    let mut total = 0.0;
    let mut last = None;
    let summary = run_episode(&mut env, &mut policy, 9, 0, |rec| {
        total += rec.outcome.reward;
        last = Some(*rec.outcome);
    })
    .unwrap();
    let last = last.unwrap();
    assert_eq!(summary.setting, Setting::Difficult);
    assert!((summary.reward - total).abs() < 1e-9);
    let expected = -0.1 * summary.steps as f64 + if summary.collision { -100.0 } else { 0.0 };
    assert!((summary.reward - expected).abs() < 1e-6);
    assert!((last.info.t - summary.steps as f64 * 0.1).abs() < 1e-9);
    assert_eq!(last.info.ego.y, env.world().get(env.ego()).center().y);
}

#[test]
fn horizon_truncates() {
    let s = scenario("halting-car");
    let mut env = Env::new(Arc::clone(&s), SettingChoice::Easy);
    env.reset(EpisodeKey::new(0, "halting-car", 0));
    let mut steps = 0;
    loop {
        // Brake to a stop and stay: never arrives.
        let out = env.step(Control::new(0.0, -3.5)).unwrap();
        steps += 1;
        if out.terminated || out.truncated {
            assert!(out.truncated && !out.terminated);
            break;
        }
    }
    assert_eq!(steps, 400, "40 s at 0.1 s per step");
}

#[test]
fn run_episodes_is_identical_for_any_thread_count() {
    let s = scenario("unprotected-turn");
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                run_episodes(
                    &s,
                    || s.named_policy("random-mode").unwrap(),
                    SettingChoice::Mixed,
                    42,
                    300,
                )
                .unwrap()
            })
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.len(), 300);
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.reward.to_bits(), y.reward.to_bits());
        assert_eq!(x, y);
    }
}

#[test]
fn step_records_carry_the_observation_the_action_came_from() {
    let s = scenario("wrong-direction");
    let mut env = Env::new(Arc::clone(&s), SettingChoice::Difficult);
    let mut policy = s.expert(1);
    let mut expected = None;
    let mut checked = 0;
    run_episode(&mut env, &mut policy, 2, 0, |rec| {
        if let Some(prev) = expected.take() {
            assert_eq!(
                rec.observation.values, prev,
                "the record's observation is the previous step's"
            );
            checked += 1;
        }
        expected = Some(rec.env.observation().values.clone());
        let a = rec.outcome.info.applied;
        assert!((-3.5..=2.0).contains(&a.acceleration));
    })
    .unwrap();
    assert!(checked > 10);
}

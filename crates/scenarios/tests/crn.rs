//! Common random numbers: two ego policies on the same episode meet the same world. Every
//! random process draws from its own stream, per step where it draws per step, so the ego's
//! choices (which decide whether an ado car reacts or is visible) never shift another
//! process's draws.

use nearmiss_scenarios::{run_episode, Env, Scenario, SettingChoice, BUILTIN};
use nearmiss_sim::geometry::Point;
use std::sync::Arc;

/// Per step: for each vehicle, its true position and, if the ego saw it, the observation's
/// error (the noise drawn for it at that step).
type Trace = Vec<Vec<(Point, Option<Point>)>>;

fn trace(s: &Arc<Scenario>, mode: usize, seed: u64, episode: u64) -> Trace {
    let mut env = Env::new(Arc::clone(s), SettingChoice::Difficult);
    let mut policy = s.expert(mode);
    let mut out = Vec::new();
    run_episode(&mut env, &mut policy, seed, episode, |rec| {
        let e = rec.env;
        let ego = e.ego();
        let truth: Vec<Point> = e
            .world()
            .entities()
            .iter()
            .enumerate()
            .filter(|(k, ent)| *k != ego.0 && ent.is_movable())
            .map(|(_, ent)| ent.center())
            .collect();
        let row = truth
            .iter()
            .zip(&e.observation().vehicles)
            .map(|(&t, o)| (t, o.map(|o| o.position - t)))
            .collect();
        out.push(row);
    })
    .unwrap();
    out
}

#[test]
fn two_policies_see_the_same_noise_at_every_step_they_share() {
    let mut compared = 0;
    for (name, _) in BUILTIN {
        let s = Arc::new(Scenario::load(name).unwrap());
        if s.spec.observation.noise.size.get() == 0.0 {
            continue;
        }
        for episode in 0..20 {
            let (a, b) = (trace(&s, 0, 11, episode), trace(&s, 1, 11, episode));
            for (ra, rb) in a.iter().zip(&b) {
                for (&(_, na), &(_, nb)) in ra.iter().zip(rb) {
                    if let (Some(na), Some(nb)) = (na, nb) {
                        assert!(
                            (na - nb).norm() < 1e-9,
                            "{name} episode {episode}: noise {na:?} vs {nb:?}"
                        );
                        compared += 1;
                    }
                }
            }
        }
    }
    assert!(compared > 1000, "only {compared} noise draws compared");
}

#[test]
fn an_ado_car_that_ignores_the_ego_drives_the_same_for_every_ego() {
    // Halting Car's leading car brakes and resumes with random accelerations drawn every step,
    // whatever the ego does; with one shared stream the ego's visibility-dependent noise
    // draws used to shift them.
    let s = Arc::new(Scenario::load("halting-car").unwrap());
    for episode in 0..20 {
        let (a, b) = (trace(&s, 0, 5, episode), trace(&s, 1, 5, episode));
        let shared = a.len().min(b.len());
        assert!(shared > 10);
        for t in 0..shared {
            for (&(pa, _), &(pb, _)) in a[t].iter().zip(&b[t]) {
                assert!((pa - pb).norm() < 1e-9, "episode {episode} step {t}");
            }
        }
    }
}

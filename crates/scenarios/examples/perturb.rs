//! How sensitive an expert is to steering errors of the size a learned mode makes:
//! `cargo run --release -p nearmiss-scenarios --example perturb -- SCENARIO MODE BIAS NOISE
//! [EPISODES] [SEED]` runs the expert with `BIAS` rad added to every steering command and
//! Gaussian noise of standard deviation `NOISE` rad (drawn from a stream of its own, so the
//! expert's own draws are those of the unperturbed run), over the imitation table's episodes
//! (mixed settings, 1,000 episodes, seed 0 by default), and prints the table's metrics.
//! `perturb SCENARIO check` runs the scenario check (`nearmiss scenarios check`) of a scenario
//! file without rebuilding the binary.
use nearmiss_scenarios::rng::Rng;
use nearmiss_scenarios::{
    run_episodes, Expert, Metrics, Observation, Policy, Scenario, SettingChoice,
};
use nearmiss_sim::Control;
use rand_distr::{Distribution, Normal};
use std::sync::Arc;

struct Perturbed {
    expert: Expert,
    bias: f64,
    noise: Normal<f64>,
    rng: Option<Rng>,
}

impl Policy for Perturbed {
    fn reset(&mut self, rng: &mut Rng) {
        let mut own = rng.clone();
        own.set_stream(rng.get_stream() ^ (1 << 40));
        own.set_word_pos(0);
        self.rng = Some(own);
        self.expert.reset(rng);
    }
    fn act(&mut self, obs: &Observation, rng: &mut Rng) -> Control {
        let u = self.expert.act(obs, rng);
        let e = self.noise.sample(self.rng.as_mut().unwrap());
        Control::new(u.steering + self.bias + e, u.acceleration)
    }
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let scenario = Arc::new(Scenario::load(&a[1]).expect("scenario"));
    if a[2] == "check" {
        // The scenario check (`nearmiss scenarios check`), without rebuilding the binary.
        let r = nearmiss_scenarios::check::check(&scenario, 1000, 0);
        for row in &r.rows {
            println!(
                "{}: difficult collisions {:.1} %, reward {:.2}",
                row.policy,
                100.0 * row.difficult.collision_rate,
                row.mixed.reward_mean
            );
        }
        for c in &r.criteria {
            println!(
                "[{}] {}: {}",
                if c.passed { "x" } else { " " },
                c.name,
                c.detail
            );
        }
        return;
    }
    let mode = (0..scenario.mode_count())
        .find(|&i| scenario.expert(i).mode_name() == a[2])
        .expect("mode");
    let bias: f64 = a[3].parse().unwrap();
    let sd: f64 = a[4].parse().unwrap();
    let n: u64 = a.get(5).map_or(1000, |s| s.parse().unwrap());
    let seed: u64 = a.get(6).map_or(0, |s| s.parse().unwrap());
    let make = || Perturbed {
        expert: scenario.expert(mode),
        bias,
        noise: Normal::new(0.0, sd).unwrap(),
        rng: None,
    };
    let eps = run_episodes(&scenario, make, SettingChoice::Mixed, seed, n).unwrap();
    let m = Metrics::of(&eps);
    println!(
        "{} {} bias {bias} noise {sd}: collision {:.1} % (easy {:.1} %), success {:.1} %, completion {:.2} s",
        a[1],
        a[2],
        100.0 * m.collision_rate,
        100.0 * m.easy_collision_rate,
        100.0 * m.success_rate,
        m.completion_time_mean
    );
}

//! The phase-transition check: evidence that a scenario is a near-accident scenario.
//!
//! With the same episodes (common random numbers) for every policy, it measures the aggressive
//! and timid experts, the scenario's hand-written switching rule and random switching, and
//! checks that
//! - the aggressive expert collides in at least 25 % of difficult episodes;
//! - the timid expert collides in at most 3 % of them;
//! - in easy episodes the timid expert takes at least 1.3 × as long as the aggressive one;
//! - the hand-written switching rule beats both single modes in mean reward (mixed settings).

use crate::env::SettingChoice;
use crate::episode::{run_episodes, Metrics};
use crate::scenario::Scenario;
use std::sync::Arc;

/// One policy's metrics in the three setting choices.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PolicyRow {
    /// Policy name.
    pub policy: String,
    /// Difficult episodes only.
    pub difficult: Metrics,
    /// Easy episodes only.
    pub easy: Metrics,
    /// Settings sampled as in training and evaluation.
    pub mixed: Metrics,
}

/// One pass/fail criterion.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Criterion {
    /// What is required.
    pub name: String,
    /// Whether it holds.
    pub passed: bool,
    /// The measured numbers.
    pub detail: String,
}

/// The full report for one scenario.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    /// Scenario name.
    pub scenario: String,
    /// Episodes per policy and setting choice.
    pub episodes: u64,
    /// Master seed.
    pub seed: u64,
    /// Metrics per policy.
    pub rows: Vec<PolicyRow>,
    /// The criteria.
    pub criteria: Vec<Criterion>,
}

impl Report {
    /// Whether every criterion holds.
    pub fn passed(&self) -> bool {
        self.criteria.iter().all(|c| c.passed)
    }

    fn row(&self, policy: &str) -> Option<&PolicyRow> {
        self.rows.iter().find(|r| r.policy == policy)
    }
}

/// Runs the check; the scenario must have modes named `aggressive` and `timid`.
pub fn check(scenario: &Arc<Scenario>, episodes: u64, seed: u64) -> Report {
    let policies = ["aggressive", "timid", "hand-switch", "random-mode"];
    let measure = |policy: &str, choice| {
        let make = || {
            scenario
                .named_policy(policy)
                .expect("a policy of every scenario")
        };
        // Experts never produce NaN actions.
        Metrics::of(
            &run_episodes(scenario, make, choice, seed, episodes).expect("finite expert actions"),
        )
    };
    let rows: Vec<PolicyRow> = policies
        .iter()
        .filter(|p| scenario.named_policy(p).is_some())
        .map(|p| PolicyRow {
            policy: p.to_string(),
            difficult: measure(p, SettingChoice::Difficult),
            easy: measure(p, SettingChoice::Easy),
            mixed: measure(p, SettingChoice::Mixed),
        })
        .collect();
    let mut report = Report {
        scenario: scenario.name().to_string(),
        episodes,
        seed,
        rows,
        criteria: Vec::new(),
    };
    let (Some(agg), Some(tim), Some(hand)) = (
        report.row("aggressive"),
        report.row("timid"),
        report.row("hand-switch"),
    ) else {
        report.criteria.push(Criterion {
            name: "modes named aggressive and timid".into(),
            passed: false,
            detail: "the scenario lacks them".into(),
        });
        return report;
    };
    let ratio = tim.easy.completion_time_mean / agg.easy.completion_time_mean;
    let best_single = agg.mixed.reward_mean.max(tim.mixed.reward_mean);
    let criteria = vec![
        Criterion {
            name: "aggressive collides in ≥ 25 % of difficult episodes".into(),
            passed: agg.difficult.collision_rate >= 0.25,
            detail: format!("{:.1} %", 100.0 * agg.difficult.collision_rate),
        },
        Criterion {
            name: "timid collides in ≤ 3 % of difficult episodes".into(),
            passed: tim.difficult.collision_rate <= 0.03,
            detail: format!("{:.1} %", 100.0 * tim.difficult.collision_rate),
        },
        Criterion {
            name: "timid takes ≥ 1.3 × as long as aggressive in easy episodes".into(),
            passed: ratio >= 1.3,
            detail: format!(
                "{:.2} s / {:.2} s = {ratio:.2}",
                tim.easy.completion_time_mean, agg.easy.completion_time_mean
            ),
        },
        Criterion {
            name: "hand-written switching beats both single modes in mean reward".into(),
            passed: hand.mixed.reward_mean > best_single,
            detail: format!(
                "{:.2} ± {:.2} vs aggressive {:.2} ± {:.2}, timid {:.2} ± {:.2}",
                hand.mixed.reward_mean,
                hand.mixed.reward_ci95,
                agg.mixed.reward_mean,
                agg.mixed.reward_ci95,
                tim.mixed.reward_mean,
                tim.mixed.reward_ci95
            ),
        },
    ];
    report.criteria = criteria;
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::BUILTIN;

    /// The built-in scenarios are near-accident scenarios (the full 1,000-episode table is in
    /// docs/scenarios.md; 400 episodes keep this test quick).
    #[test]
    fn every_builtin_scenario_passes() {
        for (name, _) in BUILTIN {
            let s = Arc::new(Scenario::builtin(name).unwrap().unwrap());
            let r = check(&s, 400, 7);
            for c in &r.criteria {
                assert!(c.passed, "{name}: {} failed: {}", c.name, c.detail);
            }
        }
    }
}

//! The seed plan: one master seed per run, and for every purpose (demonstrations of a mode,
//! noise-injected or DAgger data, a network's initialisation and shuffling, PPO, evaluation,
//! …) a seed derived by hashing (master seed, purpose, scenario, index) — never by adding
//! offsets — so that no two purposes share episodes and no purpose reaches another's by
//! counting up. An episode is then episode `k` of its purpose's seed (see [`crate::rng`]).

use crate::rng::{fnv1a64, hash_words};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// What a stream of randomness is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Purpose {
    /// Expert demonstrations of mode `index`.
    Demonstrations,
    /// Noise-injected demonstrations (DART) of mode `index`.
    NoisyDemonstrations,
    /// Switched demonstrations of mode `index`: the experts switched at random drive, mode
    /// `index`'s expert labels.
    SwitchedDemonstrations,
    /// DAgger data: index = round · 2^16 + mode.
    Dagger,
    /// The branched CoIL network's initialisation, shuffling and validation split: index =
    /// [`coil_index`] of (DAgger round, restart).
    CoilTraining,
    /// The plain IL network's.
    IlTraining,
    /// PPO: its environments' episodes, initialisation and action sampling.
    Ppo,
    /// The episodes on which the CoIL restarts' learned modes are compared with their experts,
    /// to keep the closest network (training-side: the evaluation never meets them).
    Selection,
    /// The held-out evaluation episodes.
    Evaluation,
    /// The completion-rate curve's runs.
    Completion,
    /// Episodes a person drives by hand (`nearmiss serve`'s drive page): index =
    /// [`human_index`] of (person, mode).
    HumanDemonstrations,
}

impl Purpose {
    /// Every purpose, in a fixed order.
    pub const ALL: [Purpose; 11] = [
        Purpose::Demonstrations,
        Purpose::NoisyDemonstrations,
        Purpose::SwitchedDemonstrations,
        Purpose::Dagger,
        Purpose::CoilTraining,
        Purpose::IlTraining,
        Purpose::Ppo,
        Purpose::Selection,
        Purpose::Evaluation,
        Purpose::Completion,
        Purpose::HumanDemonstrations,
    ];

    /// Its name (as in a run's configuration).
    pub fn name(self) -> &'static str {
        match self {
            Purpose::Demonstrations => "demonstrations",
            Purpose::NoisyDemonstrations => "noisy-demonstrations",
            Purpose::SwitchedDemonstrations => "switched-demonstrations",
            Purpose::Dagger => "dagger",
            Purpose::CoilTraining => "coil-training",
            Purpose::IlTraining => "il-training",
            Purpose::Ppo => "ppo",
            Purpose::Selection => "selection",
            Purpose::Evaluation => "evaluation",
            Purpose::Completion => "completion",
            Purpose::HumanDemonstrations => "human-demonstrations",
        }
    }

    /// Whether episodes of this purpose are trained on (the evaluation must not meet them).
    pub fn trains(self) -> bool {
        !matches!(self, Purpose::Evaluation | Purpose::Completion)
    }
}

/// The [`Purpose::HumanDemonstrations`] index of `person` (an anonymous id) driving `mode`:
/// each person has their own episodes of each mode.
pub fn human_index(person: &str, mode: usize) -> u64 {
    hash_words(&[fnv1a64(person.as_bytes()), mode as u64])
}

/// The DAgger index of `mode` in round `round`.
pub fn dagger_index(round: u32, mode: usize) -> u64 {
    (u64::from(round) << 16) | mode as u64
}

/// The CoIL training index of restart `restart` in DAgger round `round` (restart 0 is the
/// round itself, so a study without restarts keeps its seeds).
pub fn coil_index(round: u32, restart: u32) -> u64 {
    (u64::from(restart) << 16) | u64::from(round)
}

/// A run's seeds, all derived from its master seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeedPlan {
    /// The master seed.
    pub master: u64,
}

impl SeedPlan {
    /// The plan of master seed `master`.
    pub fn new(master: u64) -> Self {
        Self { master }
    }

    /// The seed of (`purpose`, `scenario`, `index`).
    pub fn seed(&self, purpose: Purpose, scenario: &str, index: u64) -> u64 {
        hash_words(&[
            self.master,
            fnv1a64(purpose.name().as_bytes()),
            fnv1a64(scenario.as_bytes()),
            index,
        ])
    }

    /// The seeds a study of `scenario` with `modes` modes, `dagger_rounds` rounds and
    /// `coil_restarts` CoIL trainings of the last round uses, named `purpose[index]`, for its
    /// configuration file.
    pub fn table(
        &self,
        scenario: &str,
        modes: usize,
        dagger_rounds: u32,
        coil_restarts: u32,
    ) -> BTreeMap<String, u64> {
        let mut t = BTreeMap::new();
        for p in Purpose::ALL {
            let indices: Vec<u64> = match p {
                Purpose::Demonstrations
                | Purpose::NoisyDemonstrations
                | Purpose::SwitchedDemonstrations => (0..modes as u64).collect(),
                Purpose::Dagger => (1..=dagger_rounds)
                    .flat_map(|r| (0..modes).map(move |m| dagger_index(r, m)))
                    .collect(),
                Purpose::CoilTraining => (0..dagger_rounds)
                    .map(|r| coil_index(r, 0))
                    .chain((0..coil_restarts.max(1)).map(|k| coil_index(dagger_rounds, k)))
                    .collect(),
                // Per person: not known to a study (a study given human data records the files).
                Purpose::HumanDemonstrations => vec![],
                _ => vec![0],
            };
            for i in indices {
                t.insert(format!("{}[{i}]", p.name()), self.seed(p, scenario, i));
            }
        }
        t
    }

    /// Which training purpose, if any, `seed` is of in `scenario` (checking indices below
    /// `max_index` and DAgger rounds up to 16): for refusing to evaluate on training episodes.
    pub fn training_purpose_of(&self, seed: u64, scenario: &str, max_index: u64) -> Option<String> {
        for p in Purpose::ALL.into_iter().filter(|p| p.trains()) {
            let found = match p {
                Purpose::Dagger => (1..=16u32)
                    .flat_map(|r| (0..max_index as usize).map(move |m| dagger_index(r, m)))
                    .find(|&i| self.seed(p, scenario, i) == seed),
                Purpose::CoilTraining => (0..=16u32)
                    .flat_map(|r| (0..max_index as u32).map(move |k| coil_index(r, k)))
                    .find(|&i| self.seed(p, scenario, i) == seed),
                _ => (0..max_index).find(|&i| self.seed(p, scenario, i) == seed),
            };
            if let Some(i) = found {
                return Some(format!("{}[{i}]", p.name()));
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn no_two_purposes_share_a_seed() {
        let mut seen = HashSet::new();
        for master in [0u64, 1, 31337, u64::MAX] {
            let plan = SeedPlan::new(master);
            for s in ["cross-traffic", "merge"] {
                for (name, seed) in plan.table(s, 3, 4, 3) {
                    assert!(seen.insert(seed), "{master} {s} {name} repeats a seed");
                }
            }
        }
    }

    #[test]
    fn offsets_do_not_reach_another_purpose() {
        // The old plan's failure: PPO at seed + update reached the evaluation at seed + 1000.
        let plan = SeedPlan::new(5);
        let eval = plan.seed(Purpose::Evaluation, "x", 0);
        let ppo = plan.seed(Purpose::Ppo, "x", 0);
        for k in 0..10_000u64 {
            assert_ne!(ppo.wrapping_add(k), eval);
            assert_ne!(plan.seed(Purpose::Ppo, "x", k), eval);
        }
        assert_eq!(plan.training_purpose_of(eval, "x", 8), None);
        assert_eq!(
            plan.training_purpose_of(plan.seed(Purpose::Demonstrations, "x", 1), "x", 8),
            Some("demonstrations[1]".into())
        );
        assert_eq!(
            plan.training_purpose_of(plan.seed(Purpose::Dagger, "x", dagger_index(2, 1)), "x", 8),
            Some(format!("dagger[{}]", dagger_index(2, 1)))
        );
    }
}

//! What decides a study's results: the presets and the seed plan.

use nearmiss_hreil::high_level_policy::HighLevelConfig;
use nearmiss_learn::TrainConfig;
use nearmiss_scenarios::seeds::{coil_index, dagger_index, Purpose, SeedPlan};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};

/// The scenarios of the paper, in its order.
pub const PAPER_SCENARIOS: [&str; 5] = [
    "cross-traffic",
    "halting-car",
    "wrong-direction",
    "unprotected-turn",
    "merge",
];

/// The paper's scenarios seen through cameras (its CARLA half), in its order: the first four
/// on the front detection image, Merge on its three RGB views.
pub const CAMERA_SCENARIOS: [&str; 5] = [
    "cross-traffic-camera",
    "halting-car-camera",
    "wrong-direction-camera",
    "unprotected-turn-camera",
    "merge-camera",
];

/// The methods compared, in the report's order.
pub const METHODS: [&str; 5] = ["hreil", "il", "aggressive", "timid", "random"];

/// How many times as often Merge's CoIL networks draw a keyframe as another sample, in both
/// state presets (docs/imitation.md, "Keyframes").
pub const MERGE_KEYFRAME_WEIGHT: usize = 10;

/// Everything that decides a study's results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyConfig {
    /// `quick` or `full`.
    pub preset: String,
    /// Master seed: every purpose's seed is derived from it (see [`StudyConfig::seed_plan`]).
    pub seed: u64,
    /// Scenarios (built-in names or files).
    pub scenarios: Vec<String>,
    /// Demonstration episodes per mode.
    pub demonstrations_per_mode: u64,
    /// Demonstration episodes per mode where a scenario needs another number.
    #[serde(default)]
    pub scenario_demonstrations: BTreeMap<String, u64>,
    /// The branched CoIL network's training (its seed comes from the seed plan).
    pub imitation: TrainConfig,
    /// The CoIL training where a scenario needs another one.
    #[serde(default)]
    pub scenario_imitation: BTreeMap<String, TrainConfig>,
    /// The plain IL baseline's training (its seed comes from the seed plan).
    pub plain_imitation: TrainConfig,
    /// The high-level policy's training (its seed comes from the seed plan).
    #[serde(alias = "switcher")]
    pub high_level: HighLevelConfig,
    /// Evaluation episodes per method and scenario (the paper: 100).
    pub eval_episodes: u64,
    /// Episodes on which the CoIL restarts' modes drive beside their experts to choose the
    /// one kept (absent: `eval_episodes`). A mode's Δ collision rate on 1,000 episodes (about
    /// 500 difficult) has a sampling error near 1.5 points, as large as the margins between
    /// restarts; 3,000 bring it near 0.9 at two seconds a network.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub selection_episodes: Option<u64>,
    /// Runs per method for Cross Traffic's completion-rate curve (the paper: 500).
    pub completion_runs: u64,
    /// Episodes per method recorded for the speed and trajectory figures (the first ones of
    /// the evaluation).
    pub recorded_episodes: u64,
    /// DAgger rounds after the first CoIL training, per scenario (absent: none). Each round
    /// lets every learned mode drive `demonstrations_per_mode` episodes labelled by its expert
    /// and retrains the CoIL network on everything so far. The state presets use noise
    /// injection instead, which serves them better (docs/imitation.md); the camera preset
    /// uses it for Cross Traffic, whose timid expert's creep rule 100 demonstrations cannot
    /// teach (docs/camera.md).
    #[serde(default)]
    pub dagger_rounds: BTreeMap<String, u32>,
    /// Noise-injected demonstrations (DART), per scenario: the steering error's standard
    /// deviation, radians (absent: none). Each mode's expert then also drives
    /// `demonstrations_per_mode` episodes with steering errors while the clean expert labels
    /// every state, and the CoIL network (not the plain IL baseline) trains on both sets.
    #[serde(default)]
    pub noise_injection: BTreeMap<String, f64>,
    /// Switched demonstrations, per scenario: each mode's expert also labels
    /// `demonstrations_per_mode` episodes driven by the experts switched at random every t_s
    /// (`random-mode`), and the CoIL network (not the plain IL baseline) trains on them too.
    /// H-ReIL hands a mode the states the other mode drove into, which its own expert never
    /// visits; these cover them (docs/imitation.md).
    #[serde(default, skip_serializing_if = "BTreeSet::is_empty")]
    pub switched_demonstrations: BTreeSet<String>,
    /// PPO timesteps per scenario where they differ from `high_level.ppo.total_timesteps`.
    #[serde(alias = "switcher_timesteps")]
    pub high_level_timesteps: BTreeMap<String, u64>,
    /// PPO runs from different initialisations (`ppo[k]`); the one with the best training
    /// return over its last updates is kept.
    #[serde(default = "one")]
    #[serde(alias = "switcher_restarts")]
    pub high_level_restarts: u32,
    /// How the kept high-level policy picks its mode in evaluation, written into its model
    /// card: sampled from its policy, greedy, or `select`: whichever of the two has the higher
    /// mean reward on the `selection` episodes (absent in older configs: sampled).
    #[serde(default)]
    pub decision: DecisionRule,
    /// CoIL trainings of the last round from different initialisations (`coil-training`
    /// restarts), per scenario (absent: one). Each restart's learned modes drive the
    /// `selection` episodes beside their experts; the network closest to the experts is kept.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub coil_restarts: BTreeMap<String, u32>,
    /// Human demonstrations used instead of the experts', per scenario and mode (`reproduce
    /// --human-demonstrations`); such a scenario has no noise injection and no DAgger.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub human_demonstrations: BTreeMap<String, BTreeMap<String, Vec<crate::human::GivenFile>>>,
    /// The seeds every purpose uses, per scenario (derived from `seed`; written out so that
    /// a run's configuration says exactly which episodes it trained and evaluated on).
    #[serde(default)]
    pub seeds: BTreeMap<String, BTreeMap<String, u64>>,
}

fn one() -> u32 {
    1
}

/// How a study decides how its H-ReIL policy picks a mode (see [`StudyConfig::decision`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DecisionRule {
    /// Sampled from the policy, as PPO trained it.
    #[default]
    Sampled,
    /// The most probable mode.
    Greedy,
    /// Whichever of the two earns the higher mean reward on the selection episodes (sampled
    /// on a tie).
    Select,
}

impl StudyConfig {
    /// DAgger rounds for `scenario`.
    pub fn rounds(&self, scenario: &str) -> u32 {
        self.dagger_rounds.get(scenario).copied().unwrap_or(0)
    }

    /// Episodes that choose among the CoIL restarts.
    pub fn selection_episodes(&self) -> u64 {
        self.selection_episodes.unwrap_or(self.eval_episodes)
    }

    /// CoIL trainings of `scenario`'s last round (at least one).
    pub fn coil_restarts(&self, scenario: &str) -> u32 {
        self.coil_restarts
            .get(scenario)
            .copied()
            .unwrap_or(1)
            .max(1)
    }

    /// Whether `scenario`'s CoIL network also learns from switched demonstrations.
    pub fn switched(&self, scenario: &str) -> bool {
        self.switched_demonstrations.contains(scenario)
    }

    /// The steering noise of `scenario`'s noise-injected demonstrations, if it has any.
    pub fn injected_noise(&self, scenario: &str) -> Option<f64> {
        self.noise_injection.get(scenario).copied()
    }

    /// The seed plan of the master seed.
    pub fn seed_plan(&self) -> SeedPlan {
        SeedPlan::new(self.seed)
    }

    /// The seed of (`purpose`, `scenario`, `index`).
    pub fn seed_of(&self, purpose: Purpose, scenario: &str, index: u64) -> u64 {
        self.seed_plan().seed(purpose, scenario, index)
    }

    /// The seed of mode `mode`'s DAgger data in round `round`.
    pub fn dagger_seed(&self, scenario: &str, round: u32, mode: usize) -> u64 {
        self.seed_of(Purpose::Dagger, scenario, dagger_index(round, mode))
    }

    /// The high-level training configuration for `scenario`, seeded from the plan.
    pub fn high_level_for(&self, scenario: &str) -> HighLevelConfig {
        let mut c = self.high_level.clone();
        if let Some(&t) = self.high_level_timesteps.get(scenario) {
            c.ppo.total_timesteps = t;
        }
        c.ppo.seed = self.seed_of(Purpose::Ppo, scenario, 0);
        c
    }

    /// The CoIL training configuration for `scenario` (DAgger round `round`; 0 first).
    pub fn coil_training(&self, scenario: &str, round: u32) -> TrainConfig {
        self.coil_restart(scenario, round, 0)
    }

    /// The CoIL training configuration of restart `restart` in round `round`.
    pub fn coil_restart(&self, scenario: &str, round: u32, restart: u32) -> TrainConfig {
        TrainConfig {
            seed: self.seed_of(Purpose::CoilTraining, scenario, coil_index(round, restart)),
            ..self
                .scenario_imitation
                .get(scenario)
                .unwrap_or(&self.imitation)
                .clone()
        }
    }

    /// Demonstration episodes per mode for `scenario`.
    pub fn demonstrations(&self, scenario: &str) -> u64 {
        self.scenario_demonstrations
            .get(scenario)
            .copied()
            .unwrap_or(self.demonstrations_per_mode)
    }

    /// The plain IL training configuration for `scenario`.
    pub fn il_training(&self, scenario: &str) -> TrainConfig {
        TrainConfig {
            seed: self.seed_of(Purpose::IlTraining, scenario, 0),
            ..self.plain_imitation.clone()
        }
    }

    /// The seed of the episodes that choose among `scenario`'s CoIL restarts.
    pub fn selection_seed(&self, scenario: &str) -> u64 {
        self.seed_of(Purpose::Selection, scenario, 0)
    }

    /// The evaluation episodes' seed for `scenario`.
    pub fn eval_seed(&self, scenario: &str) -> u64 {
        self.seed_of(Purpose::Evaluation, scenario, 0)
    }

    /// Records every scenario's seeds in `seeds` (for `config.json`), given each scenario's
    /// name and mode count.
    pub fn record_seeds(&mut self, scenarios: &[(String, usize)]) {
        let plan = self.seed_plan();
        self.seeds = scenarios
            .iter()
            .map(|(name, modes)| {
                let mut t = plan.table(name, *modes, self.rounds(name), self.coil_restarts(name));
                for k in 1..self.high_level_restarts {
                    t.insert(
                        format!("ppo[{k}]"),
                        plan.seed(Purpose::Ppo, name, u64::from(k)),
                    );
                }
                (name.clone(), t)
            })
            .collect();
    }

    /// The quick preset: the whole pipeline in minutes, with learned modes that match their
    /// experts (docs/hreil.md gives the measurements behind each number). The CoIL network
    /// trains every epoch with a cosine-decayed learning rate: with a constant rate and early
    /// stopping, Cross Traffic's learned timid mode collided in 16–28 % of difficult episodes
    /// at some seeds (expert < 1 %); with 5,000 demonstrations per mode and the cosine rate it
    /// stayed within 2 points at every seed tried. Merge gets 10,000 and a higher peak rate.
    /// Wrong Direction's CoIL network also learns from switched demonstrations: without them
    /// its learned timid mode collided in 2.0–2.7 % of difficult episodes at three tuning
    /// seeds (expert 0.2–0.4 %), with them as often as its expert; Cross Traffic's too (its
    /// H-ReIL then earned −23.9 and −24.8 where it earned −28.0 and −29.4 at two tuning seeds).
    /// Unprotected Turn's PPO gets 1,000,000 steps, as Merge's: at 200,000 H-ReIL was slower
    /// and collided more. Cross Traffic, Unprotected Turn and Merge train three CoIL networks
    /// and keep the one whose modes drive closest to their experts: with one, Cross Traffic's
    /// timid mode (+6 points) and Unprotected Turn's aggressive one (+12 and +14 points) fell
    /// outside the bounds at two of five fresh seeds each. Merge trains five: its restarts'
    /// learned aggressive modes collided 0–6.5 points more often than the expert on the
    /// selection episodes (mean +4, docs/imitation.md), and the kept one of three measured +6.4
    /// on the evaluation episodes at one of five fresh seeds. H-ReIL's decision rule is selected
    /// (sampled or greedy, on the selection episodes): sampling the policy, as PPO trained it,
    /// beat its argmax in Cross Traffic and Wrong Direction at five seeds of this preset (not
    /// at two of the full one), and lost to it in Merge, Unprotected Turn and Halting Car,
    /// where the unlikely draw of the aggressive mode in a risky state caused most of H-ReIL's
    /// collisions (docs/hreil.md).
    pub fn quick(seed: u64) -> Self {
        let mut high_level = HighLevelConfig::default();
        high_level.ppo.total_timesteps = 200_000;
        let imitation = TrainConfig {
            max_epochs: 20,
            samples_per_epoch: 400_000,
            cosine_lr: true,
            patience: 20,
            ..TrainConfig::default()
        };
        // Merge's aggressive expert cuts in on an episode's first step or waits; that decision
        // is one sample in about 120, and drawn as often as the others it was smoothed into a
        // partial steer that then carried on into the ado car (docs/imitation.md, "Keyframes").
        let merge = TrainConfig {
            learning_rate: 3e-3,
            keyframe_weight: Some(MERGE_KEYFRAME_WEIGHT),
            ..imitation.clone()
        };
        // The plain IL baseline is the paper's: trained as before (it need not match anyone).
        let plain_imitation = TrainConfig {
            max_epochs: 20,
            samples_per_epoch: 200_000,
            ..TrainConfig::default()
        };
        Self {
            preset: "quick".into(),
            seed,
            scenarios: PAPER_SCENARIOS.iter().map(|s| s.to_string()).collect(),
            demonstrations_per_mode: 5_000,
            scenario_demonstrations: BTreeMap::from([("merge".to_string(), 10_000)]),
            plain_imitation,
            imitation,
            scenario_imitation: BTreeMap::from([("merge".to_string(), merge)]),
            high_level,
            // At 1,000 episodes (about 500 difficult) a method that collides in 0.4 % of them
            // collides twice, which no exact test tells from never: "H-ReIL collides less than
            // IL" was inconclusive against an IL network that drove like a slower Timid. 5,000
            // cost about 6 s a scenario.
            eval_episodes: 5_000,
            selection_episodes: Some(3_000),
            completion_runs: 500,
            recorded_episodes: 40,
            dagger_rounds: BTreeMap::new(),
            noise_injection: BTreeMap::from([("merge".to_string(), 0.02)]),
            switched_demonstrations: BTreeSet::from([
                "cross-traffic".to_string(),
                "wrong-direction".to_string(),
            ]),
            // Unprotected Turn at 1,000,000 left one fresh seed's policy (51413) taking the
            // aggressive mode into 0.4 % of difficult episodes, no fewer than IL's 0.5 %; at
            // 3,000,000 it collided in none of them (mean reward −13.28 against −15.41;
            // docs/hreil.md).
            high_level_timesteps: BTreeMap::from([
                ("merge".to_string(), 1_000_000),
                ("unprotected-turn".to_string(), 3_000_000),
            ]),
            high_level_restarts: 3,
            decision: DecisionRule::Select,
            coil_restarts: BTreeMap::from([
                ("cross-traffic".to_string(), 3),
                ("unprotected-turn".to_string(), 3),
                ("merge".to_string(), 5),
            ]),
            human_demonstrations: BTreeMap::new(),
            seeds: BTreeMap::new(),
        }
    }

    /// The camera preset, the paper's CARLA half: 100 demonstrations per mode, the camera
    /// networks (docs/camera.md) and the high level on their features, on the camera variants
    /// of the five scenarios. A camera step costs about 400 µs (Merge's three RGB views
    /// 2.5 ms) where a state step costs 0.3 µs, so PPO and evaluation are smaller than the
    /// state presets': 300 evaluation episodes per method, 100,000 high-level steps of PPO
    /// (the quick preset's 200,000 at four times its learning rate).
    pub fn camera(seed: u64) -> Self {
        let mut c = Self::quick(seed);
        c.preset = "camera".into();
        c.scenarios = CAMERA_SCENARIOS.iter().map(|s| s.to_string()).collect();
        c.demonstrations_per_mode = 100;
        c.scenario_demonstrations.clear();
        c.imitation = TrainConfig {
            max_epochs: 10,
            samples_per_epoch: 40_000,
            cosine_lr: true,
            patience: 10,
            ..TrainConfig::default()
        };
        c.scenario_imitation.clear();
        c.plain_imitation = TrainConfig {
            max_epochs: 10,
            samples_per_epoch: 40_000,
            ..TrainConfig::default()
        };
        // 20,000 steps at the default rate (9 updates) left the policy at chance in Cross
        // Traffic (entropy 0.692 of ln 2 = 0.693; docs/camera.md).
        c.high_level.ppo.total_timesteps = 100_000;
        c.high_level.ppo.learning_rate = 1e-3;
        c.high_level_timesteps.clear();
        c.high_level_restarts = 1;
        // Choosing would drive 2 × 3,000 more episodes through the cameras (minutes).
        c.decision = DecisionRule::Sampled;
        c.coil_restarts.clear();
        c.noise_injection.clear();
        c.switched_demonstrations.clear();
        // From 100 demonstrations per mode the learned modes do not drive as their experts:
        // Cross Traffic's timid branch learns the median of its expert's brake/accelerate creep
        // and never slows down; at seed 52817 eight of the ten modes were outside their
        // experts' bounds (Halting Car's aggressive branch never braked for the halting car).
        // Letting the learned modes drive and the experts label (DAgger) teaches them the
        // states they reach (docs/camera.md).
        c.dagger_rounds = CAMERA_SCENARIOS
            .iter()
            .map(|s| (s.to_string(), 2))
            .collect();
        c.eval_episodes = 300;
        c.selection_episodes = None;
        c.completion_runs = 0;
        c.recorded_episodes = 20;
        c
    }

    /// The full preset: the paper's 80,000 demonstrations per mode.
    pub fn full(seed: u64) -> Self {
        let mut c = Self::quick(seed);
        c.preset = "full".into();
        c.demonstrations_per_mode = 80_000;
        c.scenario_demonstrations.clear();
        // The cosine rate through all 30 epochs removed the training-seed spread of the
        // 80,000-episode networks (docs/imitation.md).
        c.imitation = TrainConfig {
            cosine_lr: true,
            patience: 30,
            ..TrainConfig::default()
        };
        c.scenario_imitation = BTreeMap::from([(
            "merge".to_string(),
            // Merge has 51.7 million rows: at the default 500,000 samples per epoch its 30
            // epochs saw about a third of them, and at two fresh seeds four restarts of six
            // learned an aggressive mode 6.0–16.9 points above its expert. With 1,000,000 the
            // three restarts came within +1.0…+2.8 at seed 3907 and +0.7…+2.3 at 24593
            // (docs/hreil.md).
            TrainConfig {
                keyframe_weight: Some(MERGE_KEYFRAME_WEIGHT),
                samples_per_epoch: 1_000_000,
                ..c.imitation.clone()
            },
        )]);
        c.plain_imitation = TrainConfig::default();
        c.high_level.ppo.total_timesteps = 1_000_000;
        c.high_level_timesteps = BTreeMap::from([("merge".to_string(), 2_000_000)]);
        // Cross Traffic's 80,000-episode modes were within the bounds at both fresh seeds with
        // one network, and three of its networks (58 million rows each with the switched
        // demonstrations) would train one at a time: one network there.
        c.coil_restarts.remove("cross-traffic");
        // Merge's 80,000-episode aggressive modes were within the bounds at both fresh seeds
        // with three restarts (−1.2 and −1.6 points); each takes minutes.
        c.coil_restarts.insert("merge".into(), 3);
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn evaluation_never_meets_a_training_seed() {
        for master in [0u64, 7, 31337] {
            let mut c = StudyConfig::quick(master);
            c.dagger_rounds.insert("merge".into(), 2);
            let named: Vec<(String, usize)> = c.scenarios.iter().map(|s| (s.clone(), 2)).collect();
            c.record_seeds(&named);
            let mut all = HashSet::new();
            for (s, table) in &c.seeds {
                for (name, &seed) in table {
                    assert!(all.insert(seed), "{s} {name} shares a seed");
                }
                let plan = c.seed_plan();
                assert_eq!(plan.training_purpose_of(c.eval_seed(s), s, 2), None);
                assert_eq!(table["evaluation[0]"], c.eval_seed(s));
                // What the stages use is what the table records.
                assert_eq!(table["ppo[0]"], c.high_level_for(s).ppo.seed);
                assert_eq!(table["coil-training[0]"], c.coil_training(s, 0).seed);
                assert_eq!(table["il-training[0]"], c.il_training(s).seed);
                assert_eq!(table["selection[0]"], c.selection_seed(s));
            }
            assert_eq!(
                c.seeds["merge"]["dagger[131073]"],
                c.dagger_seed("merge", 2, 1)
            );
            // Merge's CoIL restarts train the last round (2) from their own seeds.
            for k in 0..3u32 {
                let key = format!("coil-training[{}]", coil_index(2, k));
                assert_eq!(c.seeds["merge"][&key], c.coil_restart("merge", 2, k).seed);
            }
        }
    }

    #[test]
    fn restarts_are_chosen_on_their_own_episode_count_or_the_evaluations() {
        let quick = StudyConfig::quick(3);
        assert_eq!(quick.selection_episodes(), 3_000);
        assert_eq!(StudyConfig::full(3).selection_episodes(), 3_000);
        // The camera preset trains one network; a configuration written before the field
        // existed chose on as many episodes as it evaluated.
        let camera = StudyConfig::camera(3);
        assert_eq!(camera.selection_episodes(), camera.eval_episodes);
        let mut older = serde_json::to_value(&quick).unwrap();
        older.as_object_mut().unwrap().remove("selection_episodes");
        let older: StudyConfig = serde_json::from_value(older).unwrap();
        assert_eq!(older.selection_episodes(), 5_000);
        assert_eq!(older.selection_episodes(), older.eval_episodes);
    }

    #[test]
    fn the_state_presets_select_the_decision_rule_and_older_configs_sample() {
        assert_eq!(StudyConfig::quick(3).decision, DecisionRule::Select);
        assert_eq!(StudyConfig::full(3).decision, DecisionRule::Select);
        assert_eq!(StudyConfig::camera(3).decision, DecisionRule::Sampled);
        let mut older = serde_json::to_value(StudyConfig::quick(3)).unwrap();
        assert_eq!(older["decision"], "select");
        older.as_object_mut().unwrap().remove("decision");
        let older: StudyConfig = serde_json::from_value(older).unwrap();
        assert_eq!(older.decision, DecisionRule::Sampled);
        let bad = serde_json::json!("argmax");
        assert!(serde_json::from_value::<DecisionRule>(bad).is_err());
    }
}

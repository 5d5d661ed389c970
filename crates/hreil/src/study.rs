//! The whole study of the paper in one call: for every scenario, collect demonstrations of
//! every mode → train the branched CoIL network and the plain IL baseline → train the H-ReIL
//! switcher with PPO → evaluate all methods on the same episodes → draw the figures; then
//! write `report.md` and `results.json`.
//!
//! Output directory:
//! ```text
//! OUT/config.json                      the resolved configuration (seeds included)
//! OUT/results.json                     {"scenarios": {name: {method: metrics}}, "seed", "config", "timings"}
//! OUT/report.md                        tables, claims, figures, configuration, timings
//! OUT/<scenario>/data/<mode>.parquet   demonstrations (+ .json sidecars)
//! OUT/<scenario>/models/{coil,il,hreil}
//! OUT/<scenario>/eval/results.json     that scenario's metrics
//! OUT/<scenario>/figures/*.png|svg
//! ```
//! Every stage writes its outputs atomically; with `resume`, stages whose outputs exist are
//! kept, so an interrupted study continues where it stopped.

use crate::evaluation::{
    self, is_difficult, EvalConfig, MethodResult, MethodSummary, Models, Recording,
};
use crate::low_level::{train_low_level, LowLevelModel, ModelError};
use crate::switcher::{run_paths, train_switcher, SwitcherConfig, SwitcherError};
use nearmiss_demos::{collect, CollectConfig, Driver};
use nearmiss_figures as fig;
use nearmiss_learn::checkpoint::write_atomically;
use nearmiss_learn::{LearnError, TrainConfig};
use nearmiss_scenarios::policy::SteeringNoise;
use nearmiss_scenarios::{Env, Scenario, SettingChoice, SpecError};
use nearmiss_sim::{Body, EntityKind};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Master-seed offset of the noise-injected demonstrations (apart from the clean ones and from
/// DAgger's rounds, which use offsets 1, 2, …).
const NOISE_SEED_OFFSET: u64 = 100;

/// The scenarios of the paper, in its order.
pub const PAPER_SCENARIOS: [&str; 5] = [
    "cross-traffic",
    "halting-car",
    "wrong-direction",
    "unprotected-turn",
    "merge",
];

/// The methods compared, in the report's order.
pub const METHODS: [&str; 5] = ["hreil", "il", "aggressive", "timid", "random"];

/// Everything that decides a study's results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StudyConfig {
    /// `quick` or `full`.
    pub preset: String,
    /// Master seed: demonstrations and PPO use it, evaluation uses `eval_seed`.
    pub seed: u64,
    /// Seed of the evaluation episodes (distinct from the training episodes).
    pub eval_seed: u64,
    /// Scenarios (built-in names or files).
    pub scenarios: Vec<String>,
    /// Demonstration episodes per mode.
    pub demonstrations_per_mode: u64,
    /// The imitation networks' training.
    pub imitation: TrainConfig,
    /// The high-level policy's training.
    pub switcher: SwitcherConfig,
    /// Evaluation episodes per method and scenario (the paper: 100).
    pub eval_episodes: u64,
    /// Runs per method for Cross Traffic's completion-rate curve (the paper: 500).
    pub completion_runs: u64,
    /// Episodes per method recorded for the speed and trajectory figures.
    pub recorded_episodes: u64,
    /// DAgger rounds after the first CoIL training, per scenario (absent: none). Each round
    /// lets every learned mode drive `demonstrations_per_mode` episodes labelled by its expert
    /// and retrains the CoIL network on everything so far. No preset uses it any more: noise
    /// injection serves Merge better (docs/imitation.md).
    #[serde(default)]
    pub dagger_rounds: BTreeMap<String, u32>,
    /// Noise-injected demonstrations (DART), per scenario: the steering error's standard
    /// deviation, radians (absent: none). Each mode's expert then also drives
    /// `demonstrations_per_mode` episodes with steering errors while the clean expert labels
    /// every state, and the CoIL network (not the plain IL baseline) trains on both sets.
    /// Merge needs it: its lane-keeping labels are otherwise all exactly 0 (docs/imitation.md).
    #[serde(default)]
    pub noise_injection: BTreeMap<String, f64>,
    /// PPO timesteps per scenario where they differ from `switcher.ppo.total_timesteps`.
    /// Merge's gain from switching is small next to its collisions, and PPO needs more steps
    /// to find it (docs/hreil.md).
    pub switcher_timesteps: BTreeMap<String, u64>,
}

impl StudyConfig {
    /// DAgger rounds for `scenario`.
    pub fn rounds(&self, scenario: &str) -> u32 {
        self.dagger_rounds.get(scenario).copied().unwrap_or(0)
    }

    /// The steering noise of `scenario`'s noise-injected demonstrations, if it has any.
    pub fn injected_noise(&self, scenario: &str) -> Option<f64> {
        self.noise_injection.get(scenario).copied()
    }

    /// The high-level training configuration for `scenario`.
    pub fn switcher_for(&self, scenario: &str) -> SwitcherConfig {
        let mut c = self.switcher.clone();
        if let Some(&t) = self.switcher_timesteps.get(scenario) {
            c.ppo.total_timesteps = t;
        }
        c
    }

    /// Stages of `scenario` (with DAgger where configured).
    pub fn stage_count(&self, scenario: &str) -> usize {
        Stage::ALL.len() + usize::from(self.rounds(scenario) > 0)
    }

    /// The quick preset: small demonstration sets and short training, for a demonstration
    /// of the whole pipeline in minutes.
    pub fn quick(seed: u64) -> Self {
        let mut switcher = SwitcherConfig::default();
        switcher.ppo.total_timesteps = 200_000;
        switcher.ppo.seed = seed;
        Self {
            preset: "quick".into(),
            seed,
            eval_seed: seed.wrapping_add(1000),
            scenarios: PAPER_SCENARIOS.iter().map(|s| s.to_string()).collect(),
            demonstrations_per_mode: 2_000,
            imitation: TrainConfig {
                max_epochs: 20,
                samples_per_epoch: 200_000,
                seed,
                ..TrainConfig::default()
            },
            switcher,
            eval_episodes: 100,
            completion_runs: 500,
            recorded_episodes: 40,
            dagger_rounds: BTreeMap::new(),
            noise_injection: BTreeMap::from([("merge".to_string(), 0.02)]),
            switcher_timesteps: BTreeMap::from([("merge".to_string(), 1_000_000)]),
        }
    }

    /// The full preset: the paper's 80,000 demonstrations per mode.
    pub fn full(seed: u64) -> Self {
        let mut c = Self::quick(seed);
        c.preset = "full".into();
        c.demonstrations_per_mode = 80_000;
        c.imitation = TrainConfig {
            seed,
            ..TrainConfig::default()
        };
        c.switcher.ppo.total_timesteps = 1_000_000;
        c.switcher_timesteps = BTreeMap::from([("merge".to_string(), 2_000_000)]);
        c
    }
}

/// The stages of one scenario.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stage {
    /// Demonstrations of every mode.
    Collect,
    /// The branched CoIL network.
    TrainCoil,
    /// DAgger rounds for the CoIL network (only where configured).
    Dagger,
    /// The plain IL baseline.
    TrainIl,
    /// The H-ReIL switcher.
    TrainHl,
    /// All methods on the same episodes.
    Eval,
    /// The figures.
    Figures,
}

impl Stage {
    /// The stages every scenario goes through, in order (DAgger follows TrainCoil where
    /// configured).
    pub const ALL: [Stage; 6] = [
        Stage::Collect,
        Stage::TrainCoil,
        Stage::TrainIl,
        Stage::TrainHl,
        Stage::Eval,
        Stage::Figures,
    ];

    /// The stage's name as the CLI shows it.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Collect => "collect",
            Stage::TrainCoil => "train-il (CoIL)",
            Stage::Dagger => "DAgger (CoIL)",
            Stage::TrainIl => "train-il (plain IL)",
            Stage::TrainHl => "train-hl (PPO)",
            Stage::Eval => "eval",
            Stage::Figures => "figures",
        }
    }
}

/// What the study reports while it runs.
#[derive(Clone, Debug)]
pub enum StudyEvent {
    /// A stage begins (`index` of `total` over the whole study).
    Start {
        /// Scenario.
        scenario: String,
        /// Stage.
        stage: Stage,
        /// 0-based position over the study.
        index: usize,
        /// Stages in the study.
        total: usize,
    },
    /// Progress inside the current stage, in [0, 1], with a short message.
    Progress(f64, String),
    /// The stage ended.
    Done {
        /// Wall time, seconds.
        seconds: f64,
        /// Its outputs existed and were kept (resume).
        reused: bool,
    },
}

/// Why the study stopped.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// A scenario could not be loaded.
    #[error(transparent)]
    Scenario(#[from] SpecError),
    /// The output directory is in the way.
    #[error("{0}")]
    Output(String),
    /// A file could not be written or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// From collection.
    #[error(transparent)]
    Demos(#[from] nearmiss_demos::DemosError),
    /// From the low-level models.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// From the high level.
    #[error(transparent)]
    Switcher(#[from] SwitcherError),
    /// From evaluation.
    #[error(transparent)]
    Eval(#[from] evaluation::EvalError),
    /// From the learners.
    #[error(transparent)]
    Learn(#[from] LearnError),
    /// From a figure.
    #[error(transparent)]
    Figure(#[from] fig::FigureError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StudyError + '_ {
    move |source| StudyError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// One stage's timing.
#[derive(Clone, Debug, Serialize)]
pub struct Timing {
    /// Scenario.
    pub scenario: String,
    /// Stage.
    pub stage: Stage,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Outputs reused from an earlier run.
    pub reused: bool,
}

/// One of the paper's claims, checked.
#[derive(Clone, Debug, Serialize)]
pub struct Claim {
    /// What is claimed.
    pub claim: String,
    /// Whether the results bear it out.
    pub holds: bool,
    /// The numbers behind it.
    pub detail: String,
}

/// A scenario's outcome.
#[derive(Clone, Debug)]
pub struct ScenarioOutcome {
    /// Scenario name.
    pub name: String,
    /// Mode names.
    pub modes: Vec<String>,
    /// Every method's evaluation.
    pub results: Vec<MethodResult>,
    /// The paper's claims, checked.
    pub claims: Vec<Claim>,
    /// Figure files (PNG), relative to the output directory.
    pub figures: Vec<(String, String)>,
}

/// The study's outcome.
#[derive(Clone, Debug)]
pub struct StudyOutcome {
    /// Per scenario.
    pub scenarios: Vec<ScenarioOutcome>,
    /// Per stage.
    pub timings: Vec<Timing>,
    /// Total wall time, seconds.
    pub seconds: f64,
}

/// Runs the study into `out`.
pub fn run_study(
    out: &Path,
    config: &StudyConfig,
    resume: bool,
    on_event: &mut dyn FnMut(StudyEvent),
) -> Result<StudyOutcome, StudyError> {
    let start = Instant::now();
    let scenarios: Vec<Arc<Scenario>> = config
        .scenarios
        .iter()
        .map(|s| Scenario::load(s).map(Arc::new))
        .collect::<Result<_, _>>()?;
    prepare_output(out, config, resume)?;
    let total = scenarios.iter().map(|s| config.stage_count(s.name())).sum();
    let mut stage_at = 0;
    let mut timings = Vec::new();
    let mut outcomes = Vec::new();
    for scenario in &scenarios {
        let mut ctx = ScenarioRun {
            scenario,
            dir: out.join(scenario.name()),
            config,
            resume,
            results: Vec::new(),
            timings: &mut timings,
            on_event: &mut *on_event,
            stage_at: &mut stage_at,
            total,
        };
        outcomes.push(ctx.run()?);
    }
    let outcome = StudyOutcome {
        scenarios: outcomes,
        timings,
        seconds: start.elapsed().as_secs_f64(),
    };
    write_results(out, config, &outcome)?;
    write_report(out, config, &outcome)?;
    Ok(outcome)
}

fn prepare_output(out: &Path, config: &StudyConfig, resume: bool) -> Result<(), StudyError> {
    let cfg_path = out.join("config.json");
    let json = serde_json::to_vec_pretty(config).unwrap_or_default();
    if cfg_path.exists() {
        if !resume {
            return Err(StudyError::Output(format!(
                "{} already holds a study; pass --resume to continue it or choose another --out",
                out.display()
            )));
        }
        let old = std::fs::read(&cfg_path).map_err(io(&cfg_path))?;
        let old: Option<StudyConfig> = serde_json::from_slice(&old).ok();
        if old.as_ref() != Some(config) {
            return Err(StudyError::Output(format!(
                "{} was made with another configuration (preset, seed or scenarios differ); \
                 --resume needs the same flags",
                cfg_path.display()
            )));
        }
        return Ok(());
    }
    if out.exists() && std::fs::read_dir(out).map_err(io(out))?.next().is_some() {
        return Err(StudyError::Output(format!(
            "{} exists and is not empty; choose another --out",
            out.display()
        )));
    }
    std::fs::create_dir_all(out).map_err(io(out))?;
    write_atomically(&cfg_path, &json)?;
    Ok(())
}

struct ScenarioRun<'a> {
    scenario: &'a Arc<Scenario>,
    dir: PathBuf,
    config: &'a StudyConfig,
    resume: bool,
    results: Vec<MethodResult>,
    timings: &'a mut Vec<Timing>,
    on_event: &'a mut dyn FnMut(StudyEvent),
    stage_at: &'a mut usize,
    total: usize,
}

impl ScenarioRun<'_> {
    fn stage(
        &mut self,
        stage: Stage,
        done_marker: Option<&Path>,
        work: impl FnOnce(&mut Self) -> Result<(), StudyError>,
    ) -> Result<(), StudyError> {
        (self.on_event)(StudyEvent::Start {
            scenario: self.scenario.name().into(),
            stage,
            index: *self.stage_at,
            total: self.total,
        });
        *self.stage_at += 1;
        let start = Instant::now();
        let reused = self.resume && done_marker.is_some_and(Path::exists);
        if !reused {
            work(self)?;
        }
        let seconds = start.elapsed().as_secs_f64();
        (self.on_event)(StudyEvent::Done { seconds, reused });
        self.timings.push(Timing {
            scenario: self.scenario.name().into(),
            stage,
            seconds,
            reused,
        });
        Ok(())
    }

    /// Trains a low-level network on `files` into `dir` as stage `stage`.
    fn train_network(
        &mut self,
        stage: Stage,
        files: &[PathBuf],
        dir: &Path,
        plain: bool,
    ) -> Result<(), StudyError> {
        let s = Arc::clone(self.scenario);
        let marker = dir.join("model.json");
        self.stage(stage, Some(&marker), |me| {
            let epochs = me.config.imitation.max_epochs as f64;
            let resume = me.resume && dir.join("checkpoints").join("checkpoint.json").exists();
            train_low_level(&s, files, dir, plain, &me.config.imitation, resume, |p| {
                if let nearmiss_learn::Progress::Epoch(e, v) = p {
                    (me.on_event)(StudyEvent::Progress(
                        e as f64 / epochs,
                        format!("epoch {e} · validation L1 {v:.4}"),
                    ));
                }
            })?;
            Ok(())
        })
    }

    fn run(&mut self) -> Result<ScenarioOutcome, StudyError> {
        let s = Arc::clone(self.scenario);
        let data = self.dir.join("data");
        let (coil, il, hreil) = run_paths(&self.dir);
        std::fs::create_dir_all(&data).map_err(io(&data))?;
        let modes: Vec<String> = s.spec.mode_names().into_iter().map(String::from).collect();
        let files: Vec<PathBuf> = modes
            .iter()
            .map(|m| data.join(format!("{m}.parquet")))
            .collect();
        let noise = self.config.injected_noise(s.name());
        let noisy_files: Vec<PathBuf> = match noise {
            Some(_) => modes
                .iter()
                .map(|m| data.join(format!("noisy-{m}.parquet")))
                .collect(),
            None => Vec::new(),
        };
        let last_file = noisy_files.last().or(files.last()).cloned();
        self.stage(Stage::Collect, last_file.as_deref(), |me| {
            let n = me.config.demonstrations_per_mode;
            let k = (files.len() + noisy_files.len()) as f64;
            for (i, f) in files.iter().enumerate() {
                let cfg = CollectConfig::new(i, me.config.seed, n);
                collect(&s, &cfg, None, f, &|_| {})?;
                (me.on_event)(StudyEvent::Progress(
                    (i + 1) as f64 / k,
                    format!("{} × {n} episodes", i + 1),
                ));
            }
            // Noise injection: the expert drives with steering errors, the clean expert labels.
            for (i, f) in noisy_files.iter().enumerate() {
                let sd = noise.unwrap_or(0.0);
                let make = || {
                    Box::new(SteeringNoise::new(s.expert(i), sd))
                        as Box<dyn nearmiss_scenarios::Policy>
                };
                let driver = Driver {
                    name: format!("noisy:{sd}:{}", modes[i]),
                    make: &make,
                };
                let cfg = CollectConfig::new(i, me.config.seed.wrapping_add(NOISE_SEED_OFFSET), n);
                collect(&s, &cfg, Some(&driver), f, &|_| {})?;
                (me.on_event)(StudyEvent::Progress(
                    (files.len() + i + 1) as f64 / k,
                    format!("{} × {n} noise-injected episodes", i + 1),
                ));
            }
            Ok(())
        })?;
        // The CoIL network learns from both sets; the plain IL baseline stays the paper's.
        let coil_files: Vec<PathBuf> = files.iter().chain(&noisy_files).cloned().collect();
        let rounds = self.config.rounds(s.name());
        let models_dir = self.dir.join("models");
        let round_dir = |r: u32| {
            if r == rounds {
                coil.clone()
            } else {
                models_dir.join(format!("coil-round{r}"))
            }
        };
        self.train_network(Stage::TrainCoil, &coil_files, &round_dir(0), false)?;
        if rounds > 0 {
            self.stage(Stage::Dagger, Some(&coil.join("model.json")), |me| {
                let mut all = coil_files.clone();
                for r in 1..=rounds {
                    let current = round_dir(r - 1);
                    let model = LowLevelModel::load(&current, &s)?;
                    for (i, mode) in modes.iter().enumerate() {
                        let make = || {
                            Box::new(model.branch_policy(i)) as Box<dyn nearmiss_scenarios::Policy>
                        };
                        let driver = Driver {
                            name: format!("mode:{}:{mode}", current.display()),
                            make: &make,
                        };
                        let f = data.join(format!("dagger{r}-{mode}.parquet"));
                        let cfg = CollectConfig::new(
                            i,
                            me.config.seed.wrapping_add(r as u64),
                            me.config.demonstrations_per_mode,
                        );
                        collect(&s, &cfg, Some(&driver), &f, &|_| {})?;
                        all.push(f);
                    }
                    (me.on_event)(StudyEvent::Progress(
                        (r as f64 - 0.5) / rounds as f64,
                        format!("round {r}: retraining on {} files", all.len()),
                    ));
                    let cfg = &me.config.imitation;
                    train_low_level(&s, &all, &round_dir(r), false, cfg, false, |_| {})?;
                }
                Ok(())
            })?;
        }
        self.train_network(Stage::TrainIl, &files, &il, true)?;
        let marker = hreil.join("model.json");
        self.stage(Stage::TrainHl, Some(&marker), |me| {
            let switcher = me.config.switcher_for(s.name());
            let total = switcher.ppo.total_timesteps.max(1) as f64;
            let resume = me.resume
                && hreil
                    .join("checkpoints")
                    .join("ppo-checkpoint.json")
                    .exists();
            train_switcher(&s, Some(&coil), &hreil, &switcher, resume, |u| {
                (me.on_event)(StudyEvent::Progress(
                    u.global_step as f64 / total,
                    format!(
                        "{} steps · return {:.2} · {:.0} steps/s",
                        u.global_step, u.episodic_return, u.steps_per_second
                    ),
                ));
            })?;
            Ok(())
        })?;
        // Evaluation always runs (it is fast and the figures need its recordings).
        self.stage(Stage::Eval, None, |me| {
            let models = Models::load(&s, Some(&coil), Some(&il), Some(&hreil))?;
            let names: Vec<String> = METHODS.iter().map(|m| m.to_string()).collect();
            let methods = evaluation::methods(&s, &models, &names)?;
            let cfg = EvalConfig {
                episodes: me.config.eval_episodes,
                seed: me.config.eval_seed,
                setting: SettingChoice::Mixed,
                decision_steps: None,
                record: me.config.recorded_episodes,
            };
            me.results = evaluation::evaluate(&s, &models, &methods, &cfg)?;
            let eval_dir = me.dir.join("eval");
            std::fs::create_dir_all(&eval_dir).map_err(io(&eval_dir))?;
            let doc = serde_json::json!({
                "scenario": s.name(),
                "seed": me.config.eval_seed,
                "episodes": me.config.eval_episodes,
                "methods": summaries(&me.results),
            });
            write_atomically(
                &eval_dir.join("results.json"),
                &serde_json::to_vec_pretty(&doc).unwrap_or_default(),
            )?;
            Ok(())
        })?;
        let mut figures = Vec::new();
        self.stage(Stage::Figures, None, |me| {
            figures = draw_figures(me, &modes, &coil, &hreil)?;
            Ok(())
        })?;
        let claims = check_claims(&self.results);
        Ok(ScenarioOutcome {
            name: s.name().into(),
            modes,
            results: std::mem::take(&mut self.results),
            claims,
            figures,
        })
    }
}

fn summaries(results: &[MethodResult]) -> serde_json::Map<String, serde_json::Value> {
    results
        .iter()
        .map(|r| {
            (
                r.name.clone(),
                serde_json::to_value(MethodSummary::from(r)).unwrap_or_default(),
            )
        })
        .collect()
}

fn stats(r: &MethodResult) -> fig::MethodStats {
    let m = &r.metrics;
    fig::MethodStats {
        name: r.name.clone(),
        reward_mean: m.reward_mean,
        reward_ci95: m.reward_ci95,
        collision_rate: m.collision_rate,
        completion_time_mean: m.completion_time_mean,
        success_rate: m.success_rate,
        episodes: m.episodes,
    }
}

fn mode_of(method: &str, mode: usize) -> usize {
    if method == "il" {
        fig::NO_MODE
    } else {
        mode
    }
}

fn draw_figures(
    run: &mut ScenarioRun<'_>,
    modes: &[String],
    coil: &Path,
    hreil: &Path,
) -> Result<Vec<(String, String)>, StudyError> {
    let s = run.scenario;
    let name = s.name().to_string();
    let dir = run.dir.join("figures");
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    let mut made = Vec::new();
    let rel = |stem: &str| format!("{name}/figures/{stem}.png");
    // Bars of every metric.
    let all: Vec<fig::MethodStats> = run.results.iter().map(stats).collect();
    fig::method_bars(&name, &all, &dir.join("metrics"))?;
    made.push((
        "Reward, collision rate and completion time".into(),
        rel("metrics"),
    ));
    // Speed against position (the paper shows Halting Car and Wrong Direction).
    if name == "halting-car" || name == "wrong-direction" {
        let runs: Vec<fig::SpeedRun> = run
            .results
            .iter()
            .filter(|r| r.name != "random")
            .flat_map(|r| {
                r.recordings
                    .iter()
                    .filter(|rec| is_difficult(rec))
                    .take(10)
                    .map(move |rec| speed_run(&r.name, rec))
            })
            .collect();
        fig::speed_profile(
            &format!("{name}: ego speed along the route (difficult episodes)"),
            &runs,
            modes,
            &dir.join("speed"),
        )?;
        made.push(("Speed against position".into(), rel("speed")));
    }
    // One difficult H-ReIL episode in the plane.
    if let Some(h) = run.results.iter().find(|r| r.name == "hreil") {
        if let Some(rec) = h
            .recordings
            .iter()
            .find(|r| is_difficult(r))
            .or(h.recordings.first())
        {
            let scene = trajectory_scene(s, rec, modes);
            fig::trajectory(
                &format!(
                    "{name}: H-ReIL, episode {} ({})",
                    rec.summary.episode,
                    if rec.summary.collision {
                        "collision"
                    } else if rec.summary.destination {
                        "arrived"
                    } else {
                        "timed out"
                    }
                ),
                &scene,
                &dir.join("trajectory"),
            )?;
            made.push(("Trajectory coloured by mode".into(), rel("trajectory")));
        }
    }
    // Completion rate against the time limit (the paper: Cross Traffic, 500 runs).
    if name == "cross-traffic" {
        let models = Models::load(s, Some(coil), Some(&run_paths(&run.dir).1), Some(hreil))?;
        let names: Vec<String> = METHODS.iter().map(|m| m.to_string()).collect();
        let methods = evaluation::methods(s, &models, &names)?;
        let cfg = EvalConfig {
            episodes: run.config.completion_runs,
            seed: run.config.eval_seed.wrapping_add(1),
            setting: SettingChoice::Mixed,
            decision_steps: None,
            record: 0,
        };
        let res = evaluation::evaluate(s, &models, &methods, &cfg)?;
        let series: Vec<fig::CompletionSeries> = res
            .iter()
            .map(|r| fig::CompletionSeries {
                method: r.name.clone(),
                completion_times: r
                    .episodes
                    .iter()
                    .map(|e| e.destination.then_some(e.time))
                    .collect(),
            })
            .collect();
        fig::completion_curve(
            &format!(
                "{name}: completion rate against the time limit ({} runs)",
                run.config.completion_runs
            ),
            &series,
            &dir.join("completion"),
        )?;
        made.push((
            "Completion rate against the time limit".into(),
            rel("completion"),
        ));
    }
    // PPO's learning curve.
    let csv_path = hreil.join("training.csv");
    let csv = std::fs::read_to_string(&csv_path).map_err(io(&csv_path))?;
    let points: Vec<(f64, f64)> = csv
        .lines()
        .skip(1)
        .filter_map(|l| {
            let mut f = l.split(',');
            let _update = f.next()?;
            let step: f64 = f.next()?.parse().ok()?;
            let ret: f64 = f.next()?.parse().ok()?;
            Some((step, ret))
        })
        .collect();
    fig::learning_curve(
        &format!("{name}: H-ReIL training (PPO)"),
        &[fig::LearningSeries {
            label: "hreil".into(),
            points,
        }],
        &dir.join("learning"),
    )?;
    made.push(("PPO learning curve".into(), rel("learning")));
    Ok(made)
}

fn speed_run(method: &str, rec: &Recording) -> fig::SpeedRun {
    fig::SpeedRun {
        method: method.into(),
        points: rec
            .steps
            .iter()
            .map(|p| fig::ProfilePoint {
                position: p.progress,
                speed: p.speed,
                mode: mode_of(method, p.mode),
            })
            .collect(),
        collision: rec.summary.collision,
    }
}

fn trajectory_scene(s: &Arc<Scenario>, rec: &Recording, modes: &[String]) -> fig::TrajectoryScene {
    let mut env = Env::new(Arc::clone(s), SettingChoice::Mixed);
    env.reset_episode(0, rec.summary.episode);
    let obstacles = env
        .world()
        .entities()
        .iter()
        .filter(|e| e.kind == EntityKind::RectangleBuilding)
        .filter_map(|e| match e.body {
            Body::Rectangle { size } => Some(fig::Rect {
                centre: (e.center().x, e.center().y),
                size: (size.x, size.y),
                heading: e.heading(),
            }),
            _ => None,
        })
        .collect();
    let cars = rec.steps.first().map_or(0, |p| p.vehicles.len());
    let ados = (0..cars)
        .map(|k| {
            rec.steps
                .iter()
                .filter_map(|p| p.vehicles.get(k).copied())
                .collect()
        })
        .collect();
    let w = &s.spec.world;
    fig::TrajectoryScene {
        obstacles,
        ego: rec.steps.iter().map(|p| (p.x, p.y, p.mode)).collect(),
        ados,
        mode_names: modes.to_vec(),
        x_range: (0.0, w.width.get()),
        y_range: (0.0, w.height.get()),
    }
}

/// Checks the paper's claims on one scenario's results.
pub fn check_claims(results: &[MethodResult]) -> Vec<Claim> {
    let get = |n: &str| results.iter().find(|r| r.name == n).map(|r| &r.metrics);
    let Some(h) = get("hreil") else {
        return Vec::new();
    };
    let mut claims = Vec::new();
    let best = results
        .iter()
        .filter(|r| r.name != "hreil")
        .max_by(|a, b| a.metrics.reward_mean.total_cmp(&b.metrics.reward_mean));
    if let Some(b) = best {
        let m = &b.metrics;
        let holds =
            h.reward_mean >= m.reward_mean || m.reward_mean - h.reward_mean <= m.reward_ci95;
        claims.push(Claim {
            claim: "H-ReIL's mean reward is the best (or within the best's 95 % interval)".into(),
            holds,
            detail: format!(
                "hreil {:.2} ± {:.2}; best other: {} {:.2} ± {:.2}",
                h.reward_mean, h.reward_ci95, b.name, m.reward_mean, m.reward_ci95
            ),
        });
    }
    for other in ["aggressive", "il", "random"] {
        if let Some(o) = get(other) {
            let holds = h.collision_rate < o.collision_rate
                || (h.collision_rate == 0.0 && o.collision_rate == 0.0);
            claims.push(Claim {
                claim: format!("H-ReIL collides less than {other}"),
                holds,
                detail: format!(
                    "{:.1} % vs {:.1} %{}",
                    100.0 * h.collision_rate,
                    100.0 * o.collision_rate,
                    if h.collision_rate == 0.0 && o.collision_rate == 0.0 {
                        " (both zero: counted as holding)"
                    } else {
                        ""
                    }
                ),
            });
        }
    }
    if let Some(t) = get("timid") {
        claims.push(Claim {
            claim: "H-ReIL completes faster than timid".into(),
            holds: h.completion_time_mean < t.completion_time_mean,
            detail: format!(
                "{:.2} s vs {:.2} s",
                h.completion_time_mean, t.completion_time_mean
            ),
        });
    }
    claims
}

fn write_results(
    out: &Path,
    config: &StudyConfig,
    outcome: &StudyOutcome,
) -> Result<(), StudyError> {
    let scenarios: serde_json::Map<String, serde_json::Value> = outcome
        .scenarios
        .iter()
        .map(|s| {
            (
                s.name.clone(),
                serde_json::Value::Object(summaries(&s.results)),
            )
        })
        .collect();
    let claims: serde_json::Map<String, serde_json::Value> = outcome
        .scenarios
        .iter()
        .map(|s| {
            (
                s.name.clone(),
                serde_json::to_value(&s.claims).unwrap_or_default(),
            )
        })
        .collect();
    let doc = serde_json::json!({
        "scenarios": scenarios,
        "seed": config.seed,
        "config": config,
        "claims": claims,
        "timings": outcome.timings,
        "seconds": outcome.seconds,
        "nearmiss_version": env!("CARGO_PKG_VERSION"),
    });
    write_atomically(
        &out.join("results.json"),
        &serde_json::to_vec_pretty(&doc).unwrap_or_default(),
    )?;
    Ok(())
}

fn write_report(
    out: &Path,
    config: &StudyConfig,
    outcome: &StudyOutcome,
) -> Result<(), StudyError> {
    let mut r = String::new();
    r.push_str(&format!(
        "# H-ReIL study ({} preset, seed {})\n\n",
        config.preset, config.seed
    ));
    r.push_str(&format!(
        "{} scenarios; {} demonstration episodes per mode; H-ReIL trained for {} high-level \
         steps (per-scenario exceptions: {:?}); {} evaluation episodes per method (seed {}, mixed settings, the same episodes \
         for every method). Total wall time {:.1} s.\n\n",
        outcome.scenarios.len(),
        config.demonstrations_per_mode,
        config.switcher.ppo.total_timesteps,
        config.switcher_timesteps,
        config.eval_episodes,
        config.eval_seed,
        outcome.seconds
    ));
    r.push_str(
        "Collision rate: over difficult-setting episodes. Completion time: over episodes that \
         reached the destination. Reward: mean ± half-width of the 95 % confidence interval.\n\n",
    );
    let holding: usize = outcome
        .scenarios
        .iter()
        .map(|s| s.claims.iter().filter(|c| c.holds).count())
        .sum();
    let all: usize = outcome.scenarios.iter().map(|s| s.claims.len()).sum();
    r.push_str(&format!(
        "**The paper's claims: {holding} of {all} hold.**\n\n"
    ));
    for s in &outcome.scenarios {
        r.push_str(&format!("## {}\n\n", s.name));
        let modes: Vec<&str> = s.modes.iter().map(String::as_str).collect();
        r.push_str(&evaluation::markdown_table(&s.results, &modes));
        r.push('\n');
        for c in &s.claims {
            r.push_str(&format!(
                "- {} {} — {}\n",
                if c.holds { "✓" } else { "✗" },
                c.claim,
                c.detail
            ));
        }
        r.push('\n');
        for (title, path) in &s.figures {
            r.push_str(&format!("![{title}]({path})\n\n"));
        }
    }
    r.push_str("## Timings\n\n| scenario | stage | seconds |\n|---|---|---|\n");
    for t in &outcome.timings {
        r.push_str(&format!(
            "| {} | {} | {:.1}{} |\n",
            t.scenario,
            t.stage.name(),
            t.seconds,
            if t.reused {
                " (kept from an earlier run)"
            } else {
                ""
            }
        ));
    }
    r.push_str("\n## Configuration\n\n```json\n");
    r.push_str(&serde_json::to_string_pretty(config).unwrap_or_default());
    r.push_str("\n```\n");
    write_atomically(&out.join("report.md"), r.as_bytes())?;
    Ok(())
}

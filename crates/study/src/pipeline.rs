//! The study's stages for every scenario: collect demonstrations of every mode → train the
//! branched CoIL network and the plain IL baseline → train the H-ReIL high-level policy with PPO →
//! evaluate all methods (and the experts) on the same held-out episodes → draw the figures;
//! then write `report.md` and `results.json`.
//!
//! Output directory:
//! ```text
//! OUT/config.json                      the resolved configuration (the seed plan included)
//! OUT/results.json                     {"scenarios": {name: {method: metrics}}, "experts", "modes", "claims", "seed", "config", "timings"}
//! OUT/report.md                        tables, claims, figures, configuration, timings
//! OUT/<scenario>/data/<mode>.parquet   demonstrations (+ .json sidecars)
//! OUT/<scenario>/models/{coil,il,hreil}
//! OUT/<scenario>/eval/results.json     that scenario's metrics
//! OUT/<scenario>/figures/*.png|svg
//! ```
//! Every stage writes its outputs atomically; with `resume`, stages whose outputs exist are
//! kept, so an interrupted study continues where it stopped. Every purpose draws its episodes
//! from the seed plan (`StudyConfig::seed_of`), so none shares episodes with another.

use crate::claims::{self, Claim};
use crate::config::{DecisionRule, StudyConfig, METHODS};
use crate::figures::draw_figures;
use crate::imitation::{train_camera_low_level, train_low_level, ImitationError};
use crate::modes::{check_modes, ModeCheck, COLLISION_BOUND, TIME_BOUND};
use crate::report::{write_report, write_results};
use crate::trainers::{Job, Trainers};
use nearmiss_demos::{collect, CollectConfig, Driver};
use nearmiss_hreil::camera_high_level::train_camera_high_level;
use nearmiss_hreil::camera_model::{is_camera_model, CameraModel};
use nearmiss_hreil::evaluation::{
    self, CameraModels, EvalConfig, MethodResult, MethodSummary, Models, Recordings,
};
use nearmiss_hreil::high_level_policy::{
    run_paths, train_high_level, Decision, HighLevelModel, HighLevelModelError,
};
use nearmiss_hreil::low_level::{LowLevelModel, ModelError};
use nearmiss_learn::camera_imitation::CameraLayers;
use nearmiss_learn::{LearnError, TrainConfig};
use nearmiss_scenarios::policy::ActionNoise;
use nearmiss_scenarios::seeds::Purpose;
use nearmiss_scenarios::{Metrics, Scenario, SettingChoice, SpecError};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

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
    /// The CoIL restart whose learned modes are closest to their experts (only where
    /// configured).
    SelectCoil,
    /// The plain IL baseline.
    TrainIl,
    /// The H-ReIL high-level policy.
    TrainHl,
    /// How H-ReIL picks its mode, sampled or greedy (only where the configuration's decision
    /// rule is not "sampled").
    Decide,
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
            Stage::SelectCoil => "select (CoIL)",
            Stage::TrainIl => "train-il (plain IL)",
            Stage::TrainHl => "train-high-level (PPO)",
            Stage::Decide => "select (H-ReIL decision)",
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
    /// From training on demonstration files.
    #[error(transparent)]
    Imitation(#[from] ImitationError),
    /// From the high level.
    #[error(transparent)]
    HighLevel(#[from] HighLevelModelError),
    /// From evaluation.
    #[error(transparent)]
    Eval(#[from] evaluation::EvalError),
    /// From the learners.
    #[error(transparent)]
    Learn(#[from] LearnError),
    /// From a figure.
    #[error(transparent)]
    Figure(#[from] nearmiss_figures::FigureError),
    /// An output could not be written (or must not be replaced).
    #[error(transparent)]
    Write(#[from] nearmiss_output::OutputError),
}

impl StudyError {
    /// Whether the user's input caused the error (exit 2), from the typed cause.
    pub fn is_user_error(&self) -> bool {
        match self {
            StudyError::Scenario(e) => e.is_user_error(),
            StudyError::Output(_) => true,
            StudyError::Io { source, .. } => nearmiss_output::io_is_user_error(source),
            StudyError::Demos(e) => e.is_user_error(),
            StudyError::Model(e) => e.is_user_error(),
            StudyError::Imitation(e) => e.is_user_error(),
            StudyError::HighLevel(e) => e.is_user_error(),
            StudyError::Eval(e) => e.is_user_error(),
            StudyError::Learn(e) => e.is_user_error(),
            StudyError::Figure(e) => e.is_user_error(),
            StudyError::Write(e) => e.is_user_error(),
        }
    }
}

pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StudyError + '_ {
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

/// A scenario's outcome.
#[derive(Clone, Debug)]
pub struct ScenarioOutcome {
    /// Scenario name.
    pub name: String,
    /// Mode names.
    pub modes: Vec<String>,
    /// Every method's evaluation.
    pub results: Vec<MethodResult>,
    /// The rule-based experts (one per mode) on the same evaluation episodes.
    pub experts: Vec<MethodResult>,
    /// The paper's claims, checked.
    pub claims: Vec<Claim>,
    /// Figure files (PNG), relative to the output directory.
    pub figures: Vec<(String, String)>,
    /// How H-ReIL picks its mode, as the study decided (`None`: sampled, not decided).
    pub decision: Option<DecisionChoice>,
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
    let mut config = config.clone();
    let named: Vec<(String, usize)> = scenarios
        .iter()
        .map(|s| (s.name().to_string(), s.mode_count()))
        .collect();
    config.record_seeds(&named);
    let config = &config;
    prepare_output(out, config, resume)?;
    let total = scenarios
        .iter()
        .map(|s| stage_count(config, s.name()))
        .sum();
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
            experts: Vec::new(),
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

/// Stages of `scenario` (with DAgger and the CoIL selection where configured).
pub fn stage_count(config: &StudyConfig, scenario: &str) -> usize {
    Stage::ALL.len()
        + usize::from(config.rounds(scenario) > 0)
        + usize::from(config.coil_restarts(scenario) > 1)
        + usize::from(config.decision != DecisionRule::Sampled)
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
        // What a killed run left half-written.
        nearmiss_output::clean_stale(out);
        return Ok(());
    }
    if out.exists() && std::fs::read_dir(out).map_err(io(out))?.next().is_some() {
        return Err(StudyError::Output(format!(
            "{} exists and is not empty; choose another --out",
            out.display()
        )));
    }
    std::fs::create_dir_all(out).map_err(io(out))?;
    nearmiss_output::write(&cfg_path, &json)?;
    Ok(())
}

struct ScenarioRun<'a> {
    scenario: &'a Arc<Scenario>,
    dir: PathBuf,
    config: &'a StudyConfig,
    resume: bool,
    results: Vec<MethodResult>,
    experts: Vec<MethodResult>,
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
        let training = if plain {
            self.config.il_training(s.name())
        } else {
            self.config.coil_training(s.name(), 0)
        };
        self.stage(stage, Some(&marker), |me| {
            let epochs = training.max_epochs as f64;
            let resume = me.resume && dir.join("checkpoints").join("checkpoint.json").exists();
            let on_progress = |p| {
                if let nearmiss_learn::Progress::Epoch(e, v) = p {
                    (me.on_event)(StudyEvent::Progress(
                        e as f64 / epochs,
                        format!("epoch {e} · validation L1 {v:.4}"),
                    ));
                }
            };
            if is_camera(&s) {
                let layers = CameraLayers::default();
                train_camera_low_level(
                    &s,
                    files,
                    dir,
                    plain,
                    &training,
                    &layers,
                    resume,
                    on_progress,
                )?;
            } else {
                train_low_level(&s, files, dir, plain, &training, resume, on_progress)?;
            }
            Ok(())
        })
    }

    /// Trains CoIL restarts `0..restarts` of round `round` on `files` into `candidate(k)`, side
    /// by side; a resumed study keeps the finished ones and resumes the ones in progress.
    fn train_candidates(
        &mut self,
        files: &[PathBuf],
        round: u32,
        restarts: u32,
        candidate: &dyn Fn(u32) -> PathBuf,
    ) -> Result<(), StudyError> {
        let s = Arc::clone(self.scenario);
        let jobs: Vec<Job> = (0..restarts)
            .map(|k| {
                let training = self.config.coil_restart(s.name(), round, k);
                Job::new(files, candidate(k), false, training, self.resume)
            })
            .collect();
        let epochs = jobs.first().map_or(1.0, |j| j.config.max_epochs as f64);
        let all: Vec<usize> = (0..jobs.len()).collect();
        let on_event = &mut *self.on_event;
        Trainers::start(s, jobs).wait(&all, |k, e, v| {
            on_event(run_progress(k, restarts as usize, e, epochs, v));
        })?;
        Ok(())
    }

    /// Keeps the CoIL restart whose learned modes drive closest to their experts on the
    /// `selection` episodes (never the evaluation's): the validation loss does not tell
    /// apart Merge's networks that cut in early from those that do not (docs/imitation.md).
    fn select_coil(
        &mut self,
        restarts: u32,
        candidate: &dyn Fn(u32) -> PathBuf,
        coil: &Path,
        models_dir: &Path,
    ) -> Result<(), StudyError> {
        let s = Arc::clone(self.scenario);
        let modes: Vec<String> = s.spec.mode_names().into_iter().map(String::from).collect();
        let cfg = EvalConfig {
            decision: None,
            episodes: self.config.selection_episodes(),
            seed: self.config.selection_seed(s.name()),
            setting: SettingChoice::Mixed,
            decision_steps: None,
            record: 0,
        };
        let experts = Models::default();
        let experts = evaluation::evaluate(
            &s,
            &experts,
            &evaluation::methods(&s, &experts, &modes)?,
            &cfg,
        )?;
        let mut runs = Vec::new();
        let mut best: Option<(f64, u32)> = None;
        for k in 0..restarts {
            let models = Models::load(&s, Some(&candidate(k)), None, None)?;
            let learned = evaluation::evaluate(
                &s,
                &models,
                &evaluation::methods(&s, &models, &modes)?,
                &cfg,
            )?;
            let checks = check_modes(&modes, &learned, &experts);
            let score = distance_to_experts(&checks);
            if best.is_none_or(|(b, _)| score < b) {
                best = Some((score, k));
            }
            runs.push(serde_json::json!({
                "run": format!("coil-run{k}"),
                "coil_training_seed": self.config.coil_restart(s.name(), self.config.rounds(s.name()), k).seed,
                "distance": if score.is_finite() { serde_json::json!(score) } else { serde_json::Value::Null },
                "modes": checks,
            }));
            (self.on_event)(StudyEvent::Progress(
                f64::from(k + 1) / f64::from(restarts),
                format!("run {}/{restarts} · distance {score:.2}", k + 1),
            ));
        }
        let kept = best.map_or(0, |(_, k)| k);
        let doc = serde_json::json!({
            "criterion": "the largest of |Δ collision rate| / 5 pp and |Δ completion time| / 10 % over the modes, on the selection episodes",
            "selection_seed": cfg.seed,
            "episodes": cfg.episodes,
            "runs": runs,
            "kept": format!("coil-run{kept}"),
        });
        if coil.exists() {
            std::fs::remove_dir_all(coil).map_err(io(coil))?;
        }
        copy_dir(&candidate(kept), coil)?;
        nearmiss_output::write(
            &models_dir.join("coil-selection.json"),
            &serde_json::to_vec_pretty(&doc).unwrap_or_default(),
        )?;
        Ok(())
    }

    /// Collects every mode's expert demonstrations (and the noise-injected and switched ones).
    fn collect_stage(
        &mut self,
        s: &Arc<Scenario>,
        files: &[PathBuf],
        extra: &Demonstrations<'_>,
        modes: &[String],
        last_file: Option<&Path>,
    ) -> Result<(), StudyError> {
        // Who drives each set; mode i's expert labels every state of mode i's file.
        enum Drive {
            Expert,
            // Noise injection: the expert drives with steering errors.
            Noisy(f64),
            // The experts, switched at random every t_s.
            Switched,
        }
        let noisy = Drive::Noisy(extra.noise.unwrap_or(0.0));
        let sets = [
            (files, Purpose::Demonstrations, Drive::Expert, "episodes"),
            (
                extra.noisy,
                Purpose::NoisyDemonstrations,
                noisy,
                "noise-injected episodes",
            ),
            (
                extra.switched,
                Purpose::SwitchedDemonstrations,
                Drive::Switched,
                "switched episodes",
            ),
        ];
        self.stage(Stage::Collect, last_file, |me| {
            let n = me.config.demonstrations(s.name());
            let k = sets.iter().map(|set| set.0.len()).sum::<usize>() as f64;
            let mut done = 0;
            for (set_files, purpose, drive, what) in &sets {
                for (i, f) in set_files.iter().enumerate() {
                    let make = || -> Box<dyn nearmiss_scenarios::Policy> {
                        match drive {
                            Drive::Noisy(sd) => Box::new(ActionNoise::new(s.expert(i), *sd, 0.0)),
                            Drive::Switched | Drive::Expert => s
                                .named_policy("random-mode")
                                .expect("every scenario has random-mode"),
                        }
                    };
                    let driver = match drive {
                        Drive::Expert => None,
                        Drive::Noisy(sd) => Some(format!("noisy:{sd}:{}", modes[i])),
                        Drive::Switched => Some(format!("random-mode:{}", modes[i])),
                    }
                    .map(|name| Driver { name, make: &make });
                    let seed = me.config.seed_of(*purpose, s.name(), i as u64);
                    let cfg = CollectConfig::new(i, seed, n);
                    collect(s, &cfg, driver.as_ref(), f, &|_| {})?;
                    done += 1;
                    (me.on_event)(StudyEvent::Progress(
                        done as f64 / k,
                        format!("{} × {n} {what}", i + 1),
                    ));
                }
            }
            Ok(())
        })
    }

    fn run(&mut self) -> Result<ScenarioOutcome, StudyError> {
        let s = Arc::clone(self.scenario);
        let data = self.dir.join("data");
        let (coil, il, hreil) = run_paths(&self.dir);
        std::fs::create_dir_all(&data).map_err(io(&data))?;
        let modes: Vec<String> = s.spec.mode_names().into_iter().map(String::from).collect();
        let human = self.config.human_demonstrations.get(s.name()).cloned();
        let files: Vec<PathBuf> = match &human {
            // People's demonstrations, every mode's files in mode order.
            Some(h) => modes
                .iter()
                .flat_map(|m| h.get(m).into_iter().flatten().map(|f| f.path.clone()))
                .collect(),
            None => modes
                .iter()
                .map(|m| data.join(format!("{m}.parquet")))
                .collect(),
        };
        let noise = self.config.injected_noise(s.name());
        let noisy_files: Vec<PathBuf> = match noise {
            Some(_) => modes
                .iter()
                .map(|m| data.join(format!("noisy-{m}.parquet")))
                .collect(),
            None => Vec::new(),
        };
        let switched_files: Vec<PathBuf> = if human.is_none() && self.config.switched(s.name()) {
            modes
                .iter()
                .map(|m| data.join(format!("switched-{m}.parquet")))
                .collect()
        } else {
            Vec::new()
        };
        let extra = Demonstrations {
            noisy: &noisy_files,
            noise,
            switched: &switched_files,
        };
        let last_file = switched_files
            .last()
            .or(noisy_files.last())
            .or(files.last())
            .cloned();
        if let Some(h) = &human {
            // Nothing to collect: the given files are checked to be the recorded ones.
            self.stage(Stage::Collect, None, |_| crate::human::check_given(h))?;
        } else {
            self.collect_stage(&s, &files, &extra, &modes, last_file.as_deref())?;
        }
        // The CoIL network learns from every set; the plain IL baseline stays the paper's.
        let coil_files: Vec<PathBuf> = files
            .iter()
            .chain(&noisy_files)
            .chain(&switched_files)
            .cloned()
            .collect();
        let rounds = self.config.rounds(s.name());
        if is_camera(&s) && self.config.coil_restarts(s.name()) > 1 {
            return Err(StudyError::Output(format!(
                "{}: CoIL restarts are for state networks; a camera scenario trains one \
                 camera network per round",
                s.name()
            )));
        }
        let models_dir = self.dir.join("models");
        let round_dir = |r: u32| {
            if r == rounds {
                coil.clone()
            } else {
                models_dir.join(format!("coil-round{r}"))
            }
        };
        // The last round trains `restarts` networks (the `coil-run{k}` candidates) where
        // configured; the selection stage keeps one of them as `coil`.
        let restarts = self.config.coil_restarts(s.name());
        let candidate = |k: u32| models_dir.join(format!("coil-run{k}"));
        // A state scenario's networks train side by side (trainers.rs): jobs 0..n are CoIL's
        // first round (its restarts where there is no DAgger), job n the plain IL baseline (last,
        // so that where memory allows one at a time the CoIL stage is the one that trains).
        let first: Vec<(PathBuf, TrainConfig)> = if rounds == 0 && restarts > 1 {
            (0..restarts)
                .map(|k| (candidate(k), self.config.coil_restart(s.name(), 0, k)))
                .collect()
        } else {
            vec![(round_dir(0), self.config.coil_training(s.name(), 0))]
        };
        let first_marker = if first.len() > 1 {
            coil.join("model.json")
        } else {
            round_dir(0).join("model.json")
        };
        let mut trainers = (!is_camera(&s)).then(|| {
            let il_job = Job::new(
                &files,
                il.clone(),
                true,
                self.config.il_training(s.name()),
                self.resume,
            );
            let coil_jobs = first.iter().map(|(dir, cfg)| {
                Job::new(&coil_files, dir.clone(), false, cfg.clone(), self.resume)
            });
            Trainers::start(
                Arc::clone(&s),
                coil_jobs.chain(std::iter::once(il_job)).collect(),
            )
        });
        match &mut trainers {
            Some(t) => self.stage(Stage::TrainCoil, Some(&first_marker), |me| {
                let n = first.len();
                let epochs = first[0].1.max_epochs as f64;
                let coil_jobs: Vec<usize> = (0..n).collect();
                t.wait(&coil_jobs, |job, e, v| {
                    if job < n {
                        (me.on_event)(run_progress(job, n, e, epochs, v));
                    }
                })?;
                Ok(())
            })?,
            None => self.train_network(Stage::TrainCoil, &coil_files, &round_dir(0), false)?,
        }
        if rounds > 0 {
            self.stage(Stage::Dagger, Some(&coil.join("model.json")), |me| {
                let mut all = coil_files.clone();
                for r in 1..=rounds {
                    let current = round_dir(r - 1);
                    let model = RoundModel::load(&current, &s)?;
                    for (i, mode) in modes.iter().enumerate() {
                        let make = || model.branch_policy(i);
                        let driver = Driver {
                            name: format!("mode:{}:{mode}", current.display()),
                            make: &make,
                        };
                        let f = data.join(format!("dagger{r}-{mode}.parquet"));
                        let cfg = CollectConfig::new(
                            i,
                            me.config.dagger_seed(s.name(), r, i),
                            me.config.demonstrations(s.name()),
                        );
                        collect(&s, &cfg, Some(&driver), &f, &|_| {})?;
                        all.push(f);
                    }
                    (me.on_event)(StudyEvent::Progress(
                        (r as f64 - 0.5) / rounds as f64,
                        format!("round {r}: retraining on {} files", all.len()),
                    ));
                    let cfg = me.config.coil_training(s.name(), r);
                    if r == rounds && restarts > 1 {
                        me.train_candidates(&all, r, restarts, &candidate)?;
                    } else if is_camera(&s) {
                        let layers = CameraLayers::default();
                        train_camera_low_level(
                            &s,
                            &all,
                            &round_dir(r),
                            false,
                            &cfg,
                            &layers,
                            false,
                            |_| {},
                        )?;
                    } else {
                        train_low_level(&s, &all, &round_dir(r), false, &cfg, false, |_| {})?;
                    }
                }
                Ok(())
            })?;
        }
        if restarts > 1 {
            self.stage(Stage::SelectCoil, Some(&coil.join("model.json")), |me| {
                me.select_coil(restarts, &candidate, &coil, &models_dir)
            })?;
        }
        match &mut trainers {
            Some(t) => self.stage(Stage::TrainIl, Some(&il.join("model.json")), |me| {
                let epochs = me.config.il_training(s.name()).max_epochs as f64;
                let (plain, mut seen) = (first.len(), false);
                let done = t.wait(&[plain], |job, e, v| {
                    if job == plain {
                        seen = true;
                        (me.on_event)(StudyEvent::Progress(
                            e as f64 / epochs,
                            format!("epoch {e} · validation L1 {v:.4}"),
                        ));
                    }
                })?;
                if !seen {
                    (me.on_event)(StudyEvent::Progress(
                        1.0,
                        format!("trained beside CoIL in {:.1} s", done[0].seconds),
                    ));
                }
                Ok(())
            })?,
            None => self.train_network(Stage::TrainIl, &files, &il, true)?,
        }
        drop(trainers);
        let marker = hreil.join("model.json");
        self.stage(Stage::TrainHl, Some(&marker), |me| {
            // PPO from `restarts` initialisations (the `ppo[k]` streams); the run with the best
            // training return over its last updates is kept. Selection sees training episodes
            // only: with one run, PPO on Cross Traffic sometimes settles on "mostly aggressive"
            // (a local optimum that random initial switching leads to).
            let restarts = me.config.high_level_restarts.max(1);
            let models = hreil.parent().map(Path::to_path_buf).unwrap_or_default();
            let run_dir = |k: u32| {
                if restarts == 1 {
                    hreil.clone()
                } else {
                    models.join(format!("hreil-run{k}"))
                }
            };
            let mut scores = Vec::new();
            for k in 0..restarts {
                let dir = run_dir(k);
                let mut high_level = me.config.high_level_for(s.name());
                high_level.ppo.seed = me.config.seed_of(Purpose::Ppo, s.name(), u64::from(k));
                let total = high_level.ppo.total_timesteps.max(1) as f64;
                if !(me.resume && dir.join("model.json").exists()) {
                    let resume =
                        me.resume && dir.join("checkpoints").join("ppo-checkpoint.json").exists();
                    let on_update = |u: &nearmiss_learn::ppo::UpdateLog| {
                        (me.on_event)(StudyEvent::Progress(
                            (f64::from(k) + u.global_step as f64 / total) / f64::from(restarts),
                            format!(
                                "run {}/{restarts} · {} steps · return {:.2} · {:.0} steps/s",
                                k + 1,
                                u.global_step,
                                u.episodic_return,
                                u.steps_per_second
                            ),
                        ));
                    };
                    if is_camera(&s) {
                        // On the camera network's features, as in the paper's CARLA networks.
                        train_camera_high_level(&s, &coil, &dir, &high_level, resume, on_update)?;
                    } else {
                        train_high_level(&s, Some(&coil), &dir, &high_level, resume, on_update)?;
                    }
                }
                scores.push(final_return(&dir.join("training.csv"))?);
            }
            if restarts > 1 {
                let best = (0..scores.len())
                    .max_by(|&a, &b| scores[a].total_cmp(&scores[b]).then(b.cmp(&a)))
                    .unwrap_or(0);
                let doc = serde_json::json!({
                    "criterion": "mean episodic training return over the last 10 updates",
                    "runs": (0..restarts).map(|k| serde_json::json!({
                        "run": format!("hreil-run{k}"),
                        "ppo_seed": me.config.seed_of(Purpose::Ppo, s.name(), u64::from(k)),
                        "final_training_return": scores[k as usize],
                    })).collect::<Vec<_>>(),
                    "kept": format!("hreil-run{best}"),
                });
                if hreil.exists() {
                    std::fs::remove_dir_all(&hreil).map_err(io(&hreil))?;
                }
                let chosen = run_dir(best as u32);
                copy_dir(&chosen, &hreil)?;
                nearmiss_output::write(
                    &models.join("hreil-selection.json"),
                    &serde_json::to_vec_pretty(&doc).unwrap_or_default(),
                )?;
            }
            Ok(())
        })?;
        let decision_doc = models_dir.join("hreil-decision.json");
        if self.config.decision != DecisionRule::Sampled {
            self.stage(Stage::Decide, Some(&decision_doc), |me| {
                me.decide(&coil, &hreil, &decision_doc)
            })?;
        }
        let decision = if decision_doc.exists() {
            let bytes = std::fs::read(&decision_doc).map_err(io(&decision_doc))?;
            Some(
                serde_json::from_slice(&bytes)
                    .map_err(|e| StudyError::Output(format!("{}: {e}", decision_doc.display())))?,
            )
        } else {
            None
        };
        // Evaluation always runs (it is fast and the figures need its recordings).
        self.stage(Stage::Eval, None, |me| {
            let names: Vec<String> = METHODS.iter().map(|m| m.to_string()).collect();
            let eval_seed = me.config.eval_seed(s.name());
            let cfg = EvalConfig {
                decision: None,
                episodes: me.config.eval_episodes,
                seed: eval_seed,
                setting: SettingChoice::Mixed,
                decision_steps: None,
                record: me.config.recorded_episodes,
            };
            me.results = if is_camera(&s) {
                let models = CameraModels::load(&s, &coil, Some(&il), Some(&hreil))?;
                let methods = evaluation::camera_methods(&s, &models, &names)?;
                evaluation::evaluate_camera(&s, &models, &methods, &cfg)?
            } else {
                let models = Models::load(&s, Some(&coil), Some(&il), Some(&hreil))?;
                let methods = evaluation::methods(&s, &models, &names)?;
                evaluation::evaluate(&s, &models, &methods, &cfg)?
            };
            // The experts on the same episodes: what the learned modes are judged against.
            let experts = Models::default();
            let names: Vec<String> = modes.clone();
            let methods = evaluation::methods(&s, &experts, &names)?;
            let cfg = EvalConfig { record: 0, ..cfg };
            me.experts = evaluation::evaluate(&s, &experts, &methods, &cfg)?;
            let eval_dir = me.dir.join("eval");
            std::fs::create_dir_all(&eval_dir).map_err(io(&eval_dir))?;
            let doc = serde_json::json!({
                "scenario": s.name(),
                "seed": eval_seed,
                "purpose": Purpose::Evaluation.name(),
                "episodes": me.config.eval_episodes,
                "methods": summaries(&me.results),
                "experts": summaries(&me.experts),
            });
            nearmiss_output::write(
                &eval_dir.join("results.json"),
                &serde_json::to_vec_pretty(&doc).unwrap_or_default(),
            )?;
            // The recorded episodes, for `nearmiss serve`'s replay and `nearmiss survey make`.
            let recordings = Recordings::of(&s, eval_seed, cfg.setting, &me.results);
            nearmiss_output::write(
                &eval_dir.join("recordings.json"),
                &serde_json::to_vec(&recordings).unwrap_or_default(),
            )?;
            Ok(())
        })?;
        let mut figures = Vec::new();
        self.stage(Stage::Figures, None, |me| {
            figures = draw_figures(&s, &me.dir, me.config, &me.results, &modes)?;
            Ok(())
        })?;
        let claims = check_claims(&self.results);
        Ok(ScenarioOutcome {
            name: s.name().into(),
            modes,
            results: std::mem::take(&mut self.results),
            experts: std::mem::take(&mut self.experts),
            claims,
            figures,
            decision,
        })
    }

    /// Writes into the kept high-level model's card how it picks its mode: as the
    /// configuration's rule says, or (`select`) whichever of sampled and greedy earns the
    /// higher mean reward on the `selection` episodes (never the evaluation's), sampled on a
    /// tie. Only the card's `decision` changes, so the stage can run again after a stop.
    fn decide(&mut self, coil: &Path, hreil: &Path, doc: &Path) -> Result<(), StudyError> {
        let s = Arc::clone(self.scenario);
        let mut model = HighLevelModel::load(hreil, &s)?;
        let cfg = |decision| EvalConfig {
            decision: Some(decision),
            episodes: self.config.selection_episodes(),
            seed: self.config.selection_seed(s.name()),
            setting: SettingChoice::Mixed,
            decision_steps: None,
            record: 0,
        };
        let fixed = |kept| DecisionChoice {
            rule: self.config.decision,
            kept,
            selection_seed: None,
            episodes: None,
            sampled: None,
            greedy: None,
        };
        let choice = match self.config.decision {
            DecisionRule::Sampled => fixed(Decision::Sampled),
            DecisionRule::Greedy => fixed(Decision::Greedy),
            DecisionRule::Select => {
                // The models are loaded once; each rule drives the same selection episodes.
                let names = vec!["hreil".to_string()];
                let camera = is_camera(&s)
                    .then(|| CameraModels::load(&s, coil, None, Some(hreil)))
                    .transpose()?;
                let state = match camera {
                    Some(_) => Models::default(),
                    None => Models::load(&s, Some(coil), None, Some(hreil))?,
                };
                let methods = match &camera {
                    Some(c) => evaluation::camera_methods(&s, c, &names)?,
                    None => evaluation::methods(&s, &state, &names)?,
                };
                let measure = |decision| -> Result<Metrics, StudyError> {
                    let r = match &camera {
                        Some(c) => evaluation::evaluate_camera(&s, c, &methods, &cfg(decision))?,
                        None => evaluation::evaluate(&s, &state, &methods, &cfg(decision))?,
                    };
                    Ok(r.first().map_or_else(Metrics::unavailable, |m| m.metrics))
                };
                let sampled = measure(Decision::Sampled)?;
                (self.on_event)(StudyEvent::Progress(
                    0.5,
                    format!("sampled · reward {:.2}", sampled.reward_mean),
                ));
                let greedy = measure(Decision::Greedy)?;
                DecisionChoice {
                    rule: DecisionRule::Select,
                    kept: if greedy.reward_mean > sampled.reward_mean {
                        Decision::Greedy
                    } else {
                        Decision::Sampled
                    },
                    selection_seed: Some(self.config.selection_seed(s.name())),
                    episodes: Some(self.config.selection_episodes()),
                    sampled: Some(sampled),
                    greedy: Some(greedy),
                }
            }
        };
        model.decision = choice.kept;
        model.save(hreil)?;
        nearmiss_output::write(doc, &serde_json::to_vec_pretty(&choice).unwrap_or_default())?;
        Ok(())
    }
}

/// How the study decided how H-ReIL picks its mode (`models/hreil-decision.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DecisionChoice {
    /// The configuration's rule.
    pub rule: DecisionRule,
    /// What the model card now says.
    pub kept: Decision,
    /// The episodes both were measured on (`select` only).
    pub selection_seed: Option<u64>,
    /// How many.
    pub episodes: Option<u64>,
    /// H-ReIL sampling its policy on them.
    pub sampled: Option<Metrics>,
    /// H-ReIL taking its most probable mode on them.
    pub greedy: Option<Metrics>,
}

/// The network a DAgger round lets drive: a state or a camera CoIL network.
enum RoundModel {
    State(LowLevelModel),
    Camera(CameraModel),
}

impl RoundModel {
    fn load(dir: &Path, scenario: &Scenario) -> Result<Self, ModelError> {
        Ok(if is_camera_model(dir) {
            Self::Camera(CameraModel::load(dir, scenario)?)
        } else {
            Self::State(LowLevelModel::load(dir, scenario)?)
        })
    }

    fn branch_policy(&self, branch: usize) -> Box<dyn nearmiss_scenarios::Policy> {
        match self {
            Self::State(m) => Box::new(m.branch_policy(branch)),
            Self::Camera(m) => Box::new(m.branch_policy(branch)),
        }
    }
}

/// Progress of epoch `epoch` of network `run` of `runs` trained side by side.
fn run_progress(run: usize, runs: usize, epoch: usize, epochs: f64, loss: f64) -> StudyEvent {
    let label = if runs > 1 {
        format!("run {}/{runs} · ", run + 1)
    } else {
        String::new()
    };
    StudyEvent::Progress(
        (run as f64 + epoch as f64 / epochs) / runs as f64,
        format!("{label}epoch {epoch} · validation L1 {loss:.4}"),
    )
}

/// Whether `scenario` is seen through cameras: its networks are then the camera networks
/// (docs/camera.md), and H-ReIL's high level reads their features.
fn is_camera(scenario: &Scenario) -> bool {
    !scenario.cameras.is_empty()
}

/// How far learned modes drive from their experts: the largest of |Δ collisions| / 5 pp and
/// |Δ time| / 10 % (1 is the bounds' edge); ∞ when a number is missing.
fn distance_to_experts(checks: &[ModeCheck]) -> f64 {
    checks
        .iter()
        .map(|c| {
            let d = (c.collision_delta_pp.abs() / (100.0 * COLLISION_BOUND))
                .max(c.time_delta_pct.abs() / (100.0 * TIME_BOUND));
            if d.is_nan() {
                f64::INFINITY
            } else {
                d
            }
        })
        .fold(0.0, f64::max)
}

/// The mean episodic return of a PPO run's last 10 updates (`training.csv`), for choosing
/// among restarts; −∞ when none finished an episode.
fn final_return(csv: &Path) -> Result<f64, StudyError> {
    let text = std::fs::read_to_string(csv).map_err(io(csv))?;
    let returns: Vec<f64> = text
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(2)?.parse::<f64>().ok())
        .collect();
    let last: Vec<f64> = returns
        .iter()
        .rev()
        .take(10)
        .copied()
        .filter(|r| r.is_finite())
        .collect();
    Ok(if last.is_empty() {
        f64::NEG_INFINITY
    } else {
        last.iter().sum::<f64>() / last.len() as f64
    })
}

/// Copies the files of `from` (one level of subdirectories deep, as a model directory has)
/// into the new directory `to`, each written atomically; `model.json` last, so a directory
/// with a card is complete.
fn copy_dir(from: &Path, to: &Path) -> Result<(), StudyError> {
    std::fs::create_dir_all(to).map_err(io(to))?;
    let mut entries: Vec<_> = std::fs::read_dir(from)
        .map_err(io(from))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .collect();
    entries.sort_by_key(|p| p.file_name() == Some(std::ffi::OsStr::new("model.json")));
    for p in entries {
        let target = to.join(p.file_name().unwrap_or_default());
        if p.is_dir() {
            copy_dir(&p, &target)?;
        } else {
            let bytes = std::fs::read(&p).map_err(io(&p))?;
            nearmiss_output::write(&target, &bytes)?;
        }
    }
    Ok(())
}

/// The paper's claims on one scenario's results (every method on the same episodes).
pub fn check_claims(results: &[MethodResult]) -> Vec<Claim> {
    let episodes: Vec<(String, Vec<claims::Episode>)> = results
        .iter()
        .map(|r| {
            let e = r
                .episodes
                .iter()
                .map(|e| claims::Episode {
                    reward: e.reward,
                    difficult: e.setting == nearmiss_scenarios::Setting::Difficult,
                    collision: e.collision,
                    destination: e.destination,
                    time: e.time,
                })
                .collect();
            (r.name.clone(), e)
        })
        .collect();
    let methods: Vec<claims::MethodEpisodes<'_>> = episodes
        .iter()
        .map(|(name, e)| claims::MethodEpisodes { name, episodes: e })
        .collect();
    claims::check_claims(&methods)
}

pub(crate) fn summaries(results: &[MethodResult]) -> serde_json::Map<String, serde_json::Value> {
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

/// The demonstrations a scenario's CoIL network learns from beside its experts' own.
struct Demonstrations<'a> {
    /// Noise-injected ones, a file per mode (none without noise injection).
    noisy: &'a [PathBuf],
    /// Their steering noise.
    noise: Option<f64>,
    /// Switched ones, a file per mode (none without).
    switched: &'a [PathBuf],
}

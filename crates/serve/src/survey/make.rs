//! `nearmiss survey make`: a survey from a run's recorded episodes, as the paper's "test set
//! that consists of 18 trajectories for each of Aggressive, Timid, IL and H-ReIL".
//!
//! Every method shows the same episodes: N episodes are drawn (seeded) from those recorded for
//! every method, so the ratings compare methods on the same situations. Trajectory ids are
//! handed out in a shuffled order, so that an id says nothing about the method behind it. The
//! survey directory gets `survey.json` and `recordings.json` (just the chosen episodes); the
//! server adds `answers.sqlite`.

use crate::error::{Result, ServeError};
use crate::replay;
use nearmiss_hreil::evaluation::Recordings;
use nearmiss_survey::{generate_secret, AttentionCheck, Scale, Survey, Trajectory};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The paper's four methods.
pub const PAPER_METHODS: [&str; 4] = ["hreil", "il", "aggressive", "timid"];

/// What to make.
#[derive(Clone, Debug)]
pub struct MakeConfig {
    /// The run directory (`nearmiss reproduce --out`), a scenario directory in it, or a
    /// recordings file.
    pub run: PathBuf,
    /// The scenario.
    pub scenario: String,
    /// Trajectories per method.
    pub per_method: usize,
    /// The methods.
    pub methods: Vec<String>,
    /// Seed of the episode choice and of the participants' orders.
    pub seed: u64,
    /// Attention checks.
    pub attention_checks: usize,
    /// The survey's id (default `SCENARIO-SEED`).
    pub id: Option<String>,
    /// The survey directory to create.
    pub out: PathBuf,
}

/// The recordings of `scenario` in `run`: `run/SCENARIO/eval/recordings.json`,
/// `run/eval/recordings.json` or `run` itself.
pub fn recordings_file(run: &Path, scenario: &str) -> Result<PathBuf> {
    let candidates = [
        run.join(scenario).join("eval").join("recordings.json"),
        run.join("eval").join("recordings.json"),
        run.to_path_buf(),
    ];
    candidates
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .ok_or_else(|| ServeError::Input {
            path: run.to_path_buf(),
            message: format!(
                "no recordings of {scenario}: expected {} (written by nearmiss reproduce, or \
                 nearmiss eval --record N)",
                candidates[0].display()
            ),
        })
}

/// Makes the survey; returns it.
pub fn make(config: &MakeConfig) -> Result<Survey> {
    let file = recordings_file(&config.run, &config.scenario)?;
    let set = replay::load(&file, file.display().to_string())?;
    let rec = &set.recordings;
    let input = |message: String| ServeError::Input {
        path: file.clone(),
        message,
    };
    if rec.scenario != config.scenario {
        return Err(input(format!(
            "records scenario {}, not {}",
            rec.scenario, config.scenario
        )));
    }
    if config.per_method == 0 {
        return Err(ServeError::BadRequest(
            "--per-method must be at least 1".into(),
        ));
    }
    let missing: Vec<&String> = config
        .methods
        .iter()
        .filter(|m| !rec.methods.contains_key(*m))
        .collect();
    if !missing.is_empty() {
        return Err(input(format!(
            "no recordings of {:?}; it has {:?}",
            missing,
            rec.methods.keys().collect::<Vec<_>>()
        )));
    }
    // Episodes recorded for every method.
    let mut common: Option<BTreeSet<u64>> = None;
    for m in &config.methods {
        let eps: BTreeSet<u64> = rec.methods[m].iter().map(|r| r.summary.episode).collect();
        common = Some(match common {
            None => eps,
            Some(c) => c.intersection(&eps).copied().collect(),
        });
    }
    let common: Vec<u64> = common.unwrap_or_default().into_iter().collect();
    if common.len() < config.per_method {
        return Err(input(format!(
            "{} episodes are recorded for every method, {} asked for; record more \
             (nearmiss eval --record N, or reproduce's recorded episodes)",
            common.len(),
            config.per_method
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(nearmiss_scenarios::rng::hash_words(&[
        config.seed,
        nearmiss_scenarios::rng::fnv1a64(b"survey-episodes"),
        nearmiss_scenarios::rng::fnv1a64(config.scenario.as_bytes()),
    ]));
    let mut chosen = common;
    chosen.shuffle(&mut rng);
    chosen.truncate(config.per_method);
    chosen.sort_unstable();

    let mut pairs: Vec<(String, u64)> = config
        .methods
        .iter()
        .flat_map(|m| chosen.iter().map(move |&e| (m.clone(), e)))
        .collect();
    pairs.shuffle(&mut rng);
    let width = pairs.len().to_string().len().max(2);
    let trajectories: Vec<Trajectory> = pairs
        .iter()
        .enumerate()
        .map(|(k, (m, e))| Trajectory {
            id: format!("t{:0width$}", k + 1),
            method: m.clone(),
            episode: *e,
            recording: "recordings.json".into(),
        })
        .collect();
    let checks = [2u8, 6, 4, 3, 5];
    let attention_checks = (0..config.attention_checks)
        .map(|k| {
            let expected = checks[k % checks.len()];
            AttentionCheck {
                id: format!("a{}", k + 1),
                prompt: format!(
                    "This is not a driving clip. To show that you are reading, choose {expected}."
                ),
                expected,
            }
        })
        .collect();
    let id = config
        .id
        .clone()
        .unwrap_or_else(|| format!("{}-{}", config.scenario, config.seed));
    let survey = Survey {
        format: nearmiss_survey::design::FORMAT.into(),
        format_version: nearmiss_survey::design::FORMAT_VERSION,
        id,
        scenario: config.scenario.clone(),
        seed: config.seed,
        title: "How good is this driving?".into(),
        consent: CONSENT.into(),
        instructions: INSTRUCTIONS.into(),
        question: "How good is this driving?".into(),
        scale: Scale::likert7(),
        trajectories,
        attention_checks,
        secret: generate_secret(),
    };
    survey.validate().map_err(|e| input(e.to_string()))?;

    // Only the chosen episodes travel with the survey.
    let subset = Recordings {
        methods: config
            .methods
            .iter()
            .map(|m| {
                let eps = rec.methods[m]
                    .iter()
                    .filter(|r| chosen.contains(&r.summary.episode))
                    .cloned()
                    .collect();
                (m.clone(), eps)
            })
            .collect(),
        ..rec.clone()
    };
    let survey_file = config.out.join(super::SURVEY_FILE);
    if survey_file.exists() {
        return Err(ServeError::Input {
            path: survey_file,
            message: "a survey is already there (its answers belong to it); choose another --out"
                .into(),
        });
    }
    std::fs::create_dir_all(&config.out).map_err(|source| ServeError::Io {
        path: config.out.clone(),
        source,
    })?;
    nearmiss_output::write(
        &config.out.join("recordings.json"),
        &serde_json::to_vec(&subset).expect("recordings serialise"),
    )?;
    survey.save(&survey_file).map_err(|e| ServeError::Input {
        path: survey_file.clone(),
        message: e.to_string(),
    })?;
    Ok(survey)
}

const CONSENT: &str = "You are invited to take part in a study of automated driving. You will \
watch short top-down animations of a red car driving among other road users and rate \
how good its driving is. It takes about as long as the animations. No personal information is \
collected; your answers are stored under a random id. You may stop at any time. By choosing \
\"I agree\" you consent to take part.";

const INSTRUCTIONS: &str = "Each clip shows one episode from above. Rate the red car (the ego \
car); the blue cars are other road users, and may appear from behind buildings. Watch each clip \
to the end, then rate how good the driving is, from 1 (very bad) to 7 (very good): think of \
safety and of getting there efficiently. Some screens check that you are reading; follow what \
they ask.";

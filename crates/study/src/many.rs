//! The study at many master seeds: one full study per seed (`OUT/seed-S/`), then, per scenario
//! and claim, at how many seeds it holds, and every metric's mean and 95 % interval across
//! seeds (`OUT/summary.md`, `OUT/summary.json`). The same summary is made of finished studies'
//! `results.json` files (`nearmiss summarize`), e.g. of one study per (seed, scenario) run as
//! separate tasks: every purpose's seed is a hash of (master seed, purpose, scenario, index),
//! so a scenario's study does not depend on which other scenarios ran beside it.

use crate::claims::{spread, tally, Claim, Spread, Verdict, VerdictCounts};
use crate::config::{StudyConfig, METHODS};
use crate::modes::ModeCheck;
use crate::pipeline::{io, run_study, DecisionChoice, StudyError, StudyEvent, StudyOutcome};
use crate::report::{mode_checks, verdict_mark};
use nearmiss_hreil::high_level_policy::Decision;
use nearmiss_metrics::Metrics;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The directory of one seed's study.
pub fn seed_dir(out: &Path, seed: u64) -> PathBuf {
    out.join(format!("seed-{seed}"))
}

/// One claim across seeds.
#[derive(Clone, Debug, Serialize)]
pub struct ClaimAcrossSeeds {
    /// The claim's id.
    pub id: String,
    /// Its sentence.
    pub claim: String,
    /// Verdict counts.
    pub counts: VerdictCounts,
    /// The verdict at each seed, in the seeds' order.
    pub verdicts: Vec<Verdict>,
}

/// A method's metrics across seeds.
#[derive(Clone, Debug, Serialize)]
pub struct MethodAcrossSeeds {
    /// Method name.
    pub method: String,
    /// Mean reward.
    pub reward_mean: Spread,
    /// Collision rate (difficult episodes).
    pub collision_rate: Spread,
    /// Mean completion time, seconds.
    pub completion_time_mean: Spread,
    /// Success rate.
    pub success_rate: Spread,
}

/// A learned mode against its expert across seeds.
#[derive(Clone, Debug, Serialize)]
pub struct ModeAcrossSeeds {
    /// Mode name.
    pub mode: String,
    /// Seeds at which it was within the bounds.
    pub within_bounds: usize,
    /// Learned − expert collision rate, percentage points.
    pub collision_delta_pp: Spread,
    /// Learned / expert − 1 completion time, per cent.
    pub time_delta_pct: Spread,
}

/// One scenario across seeds.
#[derive(Clone, Debug, Serialize)]
pub struct ScenarioAcrossSeeds {
    /// Scenario name.
    pub name: String,
    /// Per claim.
    pub claims: Vec<ClaimAcrossSeeds>,
    /// Per method.
    pub methods: Vec<MethodAcrossSeeds>,
    /// Per mode.
    pub modes: Vec<ModeAcrossSeeds>,
    /// How H-ReIL picked its mode at each seed, in the seeds' order (`None`: the study did not
    /// decide, so its card samples, or the scenario is missing at that seed).
    pub decisions: Vec<Option<Decision>>,
}

/// The whole multi-seed outcome.
#[derive(Clone, Debug, Serialize)]
pub struct SeedsSummary {
    /// The master seeds, in order.
    pub seeds: Vec<u64>,
    /// Each seed's wall time, seconds.
    pub seconds: Vec<f64>,
    /// Per scenario.
    pub scenarios: Vec<ScenarioAcrossSeeds>,
}

/// What the multi-seed summary needs of one scenario of one study: taken from a study just run
/// ([`StudyRecord::of`]) or read back from its `results.json` ([`StudyRecord::load`]).
#[derive(Clone, Debug)]
pub struct ScenarioRecord {
    /// Scenario name.
    pub name: String,
    /// Every method's metrics, in the study's method order.
    pub methods: Vec<(String, Metrics)>,
    /// The claims, checked.
    pub claims: Vec<Claim>,
    /// The learned modes against their experts.
    pub modes: Vec<ModeCheck>,
    /// How H-ReIL picks its mode, where the study decided it.
    pub decision: Option<Decision>,
}

/// One study (one master seed), as the summary sees it.
#[derive(Clone, Debug)]
pub struct StudyRecord {
    /// The master seed.
    pub seed: u64,
    /// Per scenario, in the study's order.
    pub scenarios: Vec<ScenarioRecord>,
    /// Wall time, seconds.
    pub seconds: f64,
    /// The study's configuration.
    pub config: StudyConfig,
}

/// The `results.json` fields a record is read from.
#[derive(serde::Deserialize)]
struct ResultsFile {
    scenarios: BTreeMap<String, BTreeMap<String, Metrics>>,
    #[serde(default)]
    modes: BTreeMap<String, Vec<ModeCheck>>,
    claims: BTreeMap<String, Vec<Claim>>,
    #[serde(default)]
    decisions: BTreeMap<String, DecisionChoice>,
    seed: u64,
    config: StudyConfig,
    seconds: f64,
}

impl StudyRecord {
    /// The record of a study just run.
    pub fn of(config: &StudyConfig, outcome: &StudyOutcome) -> Self {
        Self {
            seed: config.seed,
            scenarios: outcome
                .scenarios
                .iter()
                .map(|s| ScenarioRecord {
                    name: s.name.clone(),
                    methods: s
                        .results
                        .iter()
                        .map(|r| (r.name.clone(), r.metrics))
                        .collect(),
                    claims: s.claims.clone(),
                    modes: mode_checks(s),
                    decision: s.decision.as_ref().map(|d| d.kept),
                })
                .collect(),
            seconds: outcome.seconds,
            config: config.clone(),
        }
    }

    /// The record of a finished study, from its `results.json`.
    pub fn load(path: &Path) -> Result<Self, StudyError> {
        let bytes = std::fs::read(path).map_err(io(path))?;
        let r: ResultsFile = serde_json::from_slice(&bytes).map_err(|e| {
            StudyError::Output(format!(
                "{}: not a study's results.json (line {}, column {}: {e})",
                path.display(),
                e.line(),
                e.column()
            ))
        })?;
        // The study's scenario order; its methods in the study's method order.
        let scenarios = r
            .config
            .scenarios
            .iter()
            .map(|given| {
                let name = r
                    .scenarios
                    .keys()
                    .find(|k| {
                        given == *k
                            || Path::new(given)
                                .file_stem()
                                .is_some_and(|f| f == k.as_str())
                    })
                    .cloned()
                    .ok_or_else(|| {
                        StudyError::Output(format!(
                            "{}: the study ran {given:?} but its results do not have it",
                            path.display()
                        ))
                    })?;
                let mut methods: Vec<(String, Metrics)> = r.scenarios[&name]
                    .iter()
                    .map(|(m, v)| (m.clone(), *v))
                    .collect();
                methods.sort_by_key(|(m, _)| {
                    METHODS.iter().position(|x| x == m).unwrap_or(METHODS.len())
                });
                Ok(ScenarioRecord {
                    claims: r.claims.get(&name).cloned().unwrap_or_default(),
                    modes: r.modes.get(&name).cloned().unwrap_or_default(),
                    decision: r.decisions.get(&name).map(|d| d.kept),
                    methods,
                    name,
                })
            })
            .collect::<Result<_, StudyError>>()?;
        Ok(Self {
            seed: r.seed,
            scenarios,
            seconds: r.seconds,
            config: r.config,
        })
    }
}

/// The configuration without what differs between the parts of one multi-seed study (the
/// seed, the scenarios and their recorded seeds).
fn preset_of(c: &StudyConfig) -> StudyConfig {
    StudyConfig {
        seed: 0,
        scenarios: Vec::new(),
        seeds: BTreeMap::new(),
        ..c.clone()
    }
}

/// Joins studies run per (seed, scenario) — e.g. by `python -m nearmiss.sweep` — into one
/// record per seed, in ascending seed order, scenarios in the order first seen. Refused: parts
/// made with different presets or flags, and a scenario given twice at one seed.
pub fn merge_records(parts: Vec<(PathBuf, StudyRecord)>) -> Result<Vec<StudyRecord>, StudyError> {
    let Some((first_path, first)) = parts.first() else {
        return Err(StudyError::Output("no results to summarise".into()));
    };
    let preset = preset_of(&first.config);
    let first_path = first_path.clone();
    let mut by_seed: BTreeMap<u64, (StudyRecord, Vec<PathBuf>)> = BTreeMap::new();
    for (path, part) in parts {
        if preset_of(&part.config) != preset {
            return Err(StudyError::Output(format!(
                "{} was made with another preset or other flags than {}; a summary joins studies \
                 that differ only in seed and scenarios",
                path.display(),
                first_path.display()
            )));
        }
        match by_seed.get_mut(&part.seed) {
            None => {
                by_seed.insert(part.seed, (part, vec![path]));
            }
            Some((acc, paths)) => {
                for s in part.scenarios {
                    if let Some(k) = acc.scenarios.iter().position(|x| x.name == s.name) {
                        return Err(StudyError::Output(format!(
                            "seed {}: {} is in both {} and {}",
                            acc.seed,
                            s.name,
                            paths[k.min(paths.len() - 1)].display(),
                            path.display()
                        )));
                    }
                    acc.config.scenarios.push(s.name.clone());
                    acc.scenarios.push(s);
                }
                acc.seconds += part.seconds;
                paths.push(path);
            }
        }
    }
    // Every seed lists the scenarios in one order: the order they were first seen.
    let mut order: Vec<String> = Vec::new();
    for (r, _) in by_seed.values() {
        for s in &r.scenarios {
            if !order.contains(&s.name) {
                order.push(s.name.clone());
            }
        }
    }
    Ok(by_seed
        .into_values()
        .map(|(mut r, _)| {
            r.scenarios
                .sort_by_key(|s| order.iter().position(|o| *o == s.name));
            r
        })
        .collect())
}

/// Summarises one study per seed. The first study's scenarios, methods and modes set the
/// rows; a scenario or claim missing at a seed counts as "missing" there.
pub fn summarise(records: &[StudyRecord]) -> SeedsSummary {
    let mut names: Vec<&str> = Vec::new();
    for r in records {
        for s in &r.scenarios {
            if !names.contains(&s.name.as_str()) {
                names.push(&s.name);
            }
        }
    }
    let mut scenarios = Vec::new();
    for name in names {
        fn find<'r>(r: &'r StudyRecord, name: &str) -> Option<&'r ScenarioRecord> {
            r.scenarios.iter().find(|s| s.name == name)
        }
        let at = |r| find(r, name);
        let Some(s0) = records.iter().find_map(&at) else {
            continue;
        };
        let claims = s0
            .claims
            .iter()
            .map(|c| {
                let verdicts: Vec<Verdict> = records
                    .iter()
                    .map(|r| {
                        at(r)
                            .and_then(|s| s.claims.iter().find(|x| x.id == c.id))
                            .map_or(Verdict::Missing, |c| c.verdict)
                    })
                    .collect();
                ClaimAcrossSeeds {
                    id: c.id.clone(),
                    claim: c.claim.clone(),
                    counts: tally(&verdicts),
                    verdicts,
                }
            })
            .collect();
        let methods = s0
            .methods
            .iter()
            .map(|(method, _)| {
                let values = |f: &dyn Fn(&Metrics) -> f64| {
                    let v: Vec<f64> = records
                        .iter()
                        .filter_map(|r| {
                            at(r)?
                                .methods
                                .iter()
                                .find(|(m, _)| m == method)
                                .map(|(_, x)| f(x))
                        })
                        .collect();
                    spread(&v)
                };
                MethodAcrossSeeds {
                    method: method.clone(),
                    reward_mean: values(&|m| m.reward_mean),
                    collision_rate: values(&|m| m.collision_rate),
                    completion_time_mean: values(&|m| m.completion_time_mean),
                    success_rate: values(&|m| m.success_rate),
                }
            })
            .collect();
        let modes = s0
            .modes
            .iter()
            .map(|m0| {
                let checks: Vec<&ModeCheck> = records
                    .iter()
                    .filter_map(|r| at(r)?.modes.iter().find(|c| c.mode == m0.mode))
                    .collect();
                ModeAcrossSeeds {
                    mode: m0.mode.clone(),
                    within_bounds: checks.iter().filter(|c| c.within_bounds).count(),
                    collision_delta_pp: spread(
                        &checks
                            .iter()
                            .map(|c| c.collision_delta_pp)
                            .collect::<Vec<_>>(),
                    ),
                    time_delta_pct: spread(
                        &checks.iter().map(|c| c.time_delta_pct).collect::<Vec<_>>(),
                    ),
                }
            })
            .collect();
        scenarios.push(ScenarioAcrossSeeds {
            name: name.to_string(),
            claims,
            methods,
            modes,
            decisions: records
                .iter()
                .map(|r| at(r).and_then(|s| s.decision))
                .collect(),
        });
    }
    SeedsSummary {
        seeds: records.iter().map(|r| r.seed).collect(),
        seconds: records.iter().map(|r| r.seconds).collect(),
        scenarios,
    }
}

/// Writes `out/summary.json` and `out/summary.md` of `records`.
pub fn write_summary(
    out: &Path,
    config: &StudyConfig,
    records: &[StudyRecord],
) -> Result<SeedsSummary, StudyError> {
    let summary = summarise(records);
    nearmiss_output::write(
        &out.join("summary.json"),
        &serde_json::to_vec_pretty(&summary).unwrap_or_default(),
    )?;
    nearmiss_output::write(
        &out.join("summary.md"),
        summary_markdown(config, &summary).as_bytes(),
    )?;
    Ok(summary)
}

fn fmt_spread(s: &Spread, scale: f64, p: usize) -> String {
    if s.n == 0 || !s.mean.is_finite() {
        return "n/a".into();
    }
    match s.ci95 {
        Some((lo, hi)) => format!(
            "{:.p$} [{:.p$}, {:.p$}]",
            scale * s.mean,
            scale * lo,
            scale * hi
        ),
        None => format!("{:.p$}", scale * s.mean),
    }
}

/// The summary as Markdown.
pub fn summary_markdown(config: &StudyConfig, summary: &SeedsSummary) -> String {
    let k = summary.seeds.len();
    let mut r = format!(
        "# H-ReIL study at {k} seeds ({} preset)\n\nMaster seeds: {:?}. Wall time per seed: {}. \
         Each seed's full report: `seed-S/report.md`. Metrics: mean across seeds [95 % t \
         interval across seeds].\n\n",
        config.preset,
        summary.seeds,
        summary
            .seconds
            .iter()
            .map(|s| format!("{s:.0} s"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let holding: usize = summary
        .scenarios
        .iter()
        .flat_map(|s| &s.claims)
        .filter(|c| c.counts.holds == k)
        .count();
    let claims: usize = summary.scenarios.iter().map(|s| s.claims.len()).sum();
    r.push_str(&format!(
        "**Claims holding at every seed: {holding} of {claims}.**\n\n"
    ));
    for s in &summary.scenarios {
        r.push_str(&format!("## {}\n\n| claim | holds | not testable | inconclusive | contradicted | missing | per seed |\n|---|---|---|---|---|---|---|\n", s.name));
        for c in &s.claims {
            let per: Vec<&str> = c
                .verdicts
                .iter()
                .map(|v| verdict_mark(*v).split(' ').next().unwrap_or("?"))
                .collect();
            r.push_str(&format!(
                "| {} | {}/{k} | {} | {} | {} | {} | {} |\n",
                c.claim,
                c.counts.holds,
                c.counts.not_testable,
                c.counts.inconclusive,
                c.counts.contradicted,
                c.counts.missing,
                per.join(" ")
            ));
        }
        r.push_str("\n| method | reward | collision rate (%) | completion time (s) | success (%) |\n|---|---|---|---|---|\n");
        for m in &s.methods {
            r.push_str(&format!(
                "| {} | {} | {} | {} | {} |\n",
                m.method,
                fmt_spread(&m.reward_mean, 1.0, 2),
                fmt_spread(&m.collision_rate, 100.0, 1),
                fmt_spread(&m.completion_time_mean, 1.0, 2),
                fmt_spread(&m.success_rate, 100.0, 1)
            ));
        }
        r.push_str("\n| learned mode | within bounds | Δ collisions (pp) | Δ time (%) |\n|---|---|---|---|\n");
        for m in &s.modes {
            r.push_str(&format!(
                "| {} | {}/{k} | {} | {} |\n",
                m.mode,
                m.within_bounds,
                fmt_spread(&m.collision_delta_pp, 1.0, 1),
                fmt_spread(&m.time_delta_pct, 1.0, 1)
            ));
        }
        if s.decisions.iter().any(Option::is_some) {
            let greedy = s
                .decisions
                .iter()
                .filter(|d| **d == Some(Decision::Greedy))
                .count();
            let per: Vec<&str> = s
                .decisions
                .iter()
                .map(|d| d.map_or("–", Decision::name))
                .collect();
            r.push_str(&format!(
                "\nH-ReIL's decision rule (chosen on the selection episodes): greedy at {greedy} \
                 of {k} seeds ({}).\n",
                per.join(", ")
            ));
        }
        r.push('\n');
    }
    r
}

/// What a multi-seed run records of its inputs (a resume must match it).
#[derive(Serialize, serde::Deserialize, PartialEq)]
struct SeedsManifest {
    seeds: Vec<u64>,
    config: StudyConfig,
}

/// Runs the study at every seed in `seeds` into `out/seed-S/` and writes the summary;
/// `on_event` gets (seed index, event).
pub fn run_seeds(
    out: &Path,
    base: &StudyConfig,
    seeds: &[u64],
    resume: bool,
    on_event: &mut dyn FnMut(usize, StudyEvent),
) -> Result<(SeedsSummary, f64), StudyError> {
    let start = Instant::now();
    let manifest = SeedsManifest {
        seeds: seeds.to_vec(),
        config: base.clone(),
    };
    let path = out.join("seeds.json");
    if path.exists() {
        let old = std::fs::read(&path).map_err(io(&path))?;
        let same = serde_json::from_slice::<SeedsManifest>(&old).is_ok_and(|m| m == manifest);
        if !resume {
            return Err(StudyError::Output(format!(
                "{} already holds a multi-seed study; pass --resume to continue it or choose another --out",
                out.display()
            )));
        }
        if !same {
            return Err(StudyError::Output(format!(
                "{} was made with other seeds or another configuration; --resume needs the same flags",
                path.display()
            )));
        }
    } else {
        if out.exists() && std::fs::read_dir(out).map_err(io(out))?.next().is_some() {
            return Err(StudyError::Output(format!(
                "{} exists and is not empty; choose another --out",
                out.display()
            )));
        }
        std::fs::create_dir_all(out).map_err(io(out))?;
        nearmiss_output::write(
            &path,
            &serde_json::to_vec_pretty(&manifest).unwrap_or_default(),
        )?;
    }
    let mut records = Vec::new();
    for (i, &seed) in seeds.iter().enumerate() {
        let config = StudyConfig {
            seed,
            ..base.clone()
        };
        let dir = seed_dir(out, seed);
        let resume_this = resume && dir.join("config.json").exists();
        let outcome = run_study(&dir, &config, resume_this, &mut |e| on_event(i, e))?;
        records.push(StudyRecord::of(&config, &outcome));
    }
    let summary = write_summary(out, base, &records)?;
    Ok((summary, start.elapsed().as_secs_f64()))
}

//! The study at many master seeds: one full study per seed (`OUT/seed-S/`), then, per scenario
//! and claim, at how many seeds it holds, and every metric's mean and 95 % interval across
//! seeds (`OUT/summary.md`, `OUT/summary.json`).

use crate::claims::{spread, tally, Spread, Verdict, VerdictCounts};
use crate::config::StudyConfig;
use crate::pipeline::{io, run_study, ScenarioOutcome, StudyError, StudyEvent, StudyOutcome};
use crate::report::{mode_checks, verdict_mark};
use serde::Serialize;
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

/// Summarises one study per seed (the same scenarios in each).
pub fn summarise(seeds: &[u64], outcomes: &[StudyOutcome]) -> SeedsSummary {
    let mut scenarios = Vec::new();
    if let Some(first) = outcomes.first() {
        for (k, s0) in first.scenarios.iter().enumerate() {
            fn at<'o>(o: &'o StudyOutcome, k: usize, name: &str) -> Option<&'o ScenarioOutcome> {
                o.scenarios.get(k).filter(|s| s.name == name)
            }
            let at = |o| at(o, k, &s0.name);
            let claims = s0
                .claims
                .iter()
                .enumerate()
                .map(|(ci, c)| {
                    let verdicts: Vec<Verdict> = outcomes
                        .iter()
                        .map(|o| {
                            at(o)
                                .and_then(|s| s.claims.get(ci))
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
                .results
                .iter()
                .map(|r| {
                    let values = |f: &dyn Fn(&nearmiss_scenarios::Metrics) -> f64| {
                        let v: Vec<f64> = outcomes
                            .iter()
                            .filter_map(|o| {
                                at(o)?
                                    .results
                                    .iter()
                                    .find(|x| x.name == r.name)
                                    .map(|x| f(&x.metrics))
                            })
                            .collect();
                        spread(&v)
                    };
                    MethodAcrossSeeds {
                        method: r.name.clone(),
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
                .map(|m| {
                    let checks: Vec<_> = outcomes
                        .iter()
                        .filter_map(|o| mode_checks(at(o)?).into_iter().find(|c| &c.mode == m))
                        .collect();
                    ModeAcrossSeeds {
                        mode: m.clone(),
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
                name: s0.name.clone(),
                claims,
                methods,
                modes,
            });
        }
    }
    SeedsSummary {
        seeds: seeds.to_vec(),
        seconds: outcomes.iter().map(|o| o.seconds).collect(),
        scenarios,
    }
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
    let mut outcomes = Vec::new();
    for (i, &seed) in seeds.iter().enumerate() {
        let config = StudyConfig {
            seed,
            ..base.clone()
        };
        let dir = seed_dir(out, seed);
        let resume_this = resume && dir.join("config.json").exists();
        outcomes.push(run_study(&dir, &config, resume_this, &mut |e| {
            on_event(i, e)
        })?);
    }
    let summary = summarise(seeds, &outcomes);
    nearmiss_output::write(
        &out.join("summary.json"),
        &serde_json::to_vec_pretty(&summary).unwrap_or_default(),
    )?;
    nearmiss_output::write(
        &out.join("summary.md"),
        summary_markdown(base, &summary).as_bytes(),
    )?;
    Ok((summary, start.elapsed().as_secs_f64()))
}

//! A study's `results.json` and `report.md`.

use crate::claims::{tally, Claim, Verdict};
use crate::config::StudyConfig;
use crate::modes::{check_modes, ModeCheck, COLLISION_BOUND, TIME_BOUND};
use crate::pipeline::{summaries, DecisionChoice, ScenarioOutcome, StudyError, StudyOutcome};
use nearmiss_hreil::evaluation;
use nearmiss_hreil::high_level_policy::Decision;
use std::path::Path;

/// The verdict as the report writes it.
pub fn verdict_mark(v: Verdict) -> &'static str {
    match v {
        Verdict::Holds => "✓ holds",
        Verdict::NotTestable => "– not testable",
        Verdict::Inconclusive => "? inconclusive",
        Verdict::Contradicted => "✗ contradicted",
        Verdict::Missing => "✗ missing",
    }
}

/// Learned modes against experts for one scenario.
pub fn mode_checks(s: &ScenarioOutcome) -> Vec<ModeCheck> {
    check_modes(&s.modes, &s.results, &s.experts)
}

fn num(x: Option<f64>, p: usize) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:.p$}"),
        _ => "n/a".into(),
    }
}

/// A claim's numbers in one line.
pub fn claim_numbers(c: &Claim) -> String {
    let mut parts = Vec::new();
    if let Some(e) = c.estimate {
        parts.push(format!("difference {}", num(Some(e), 3)));
    }
    if let Some((lo, hi)) = c.ci95 {
        parts.push(format!(
            "95 % CI [{}, {}]",
            num(Some(lo), 3),
            num(Some(hi), 3)
        ));
    }
    if let Some(p) = c.p_value {
        parts.push(format!("p = {p:.2e}"));
    }
    parts.push(format!("n = {}", c.n));
    parts.join(", ")
}

/// How H-ReIL picked its mode, and why (one sentence).
pub fn decision_line(d: &DecisionChoice) -> String {
    let pick = match d.kept {
        Decision::Sampled => "samples its mode from its policy",
        Decision::Greedy => "takes its most probable mode",
    };
    match (&d.sampled, &d.greedy, d.episodes) {
        (Some(s), Some(g), Some(n)) => format!(
            "H-ReIL {pick} at each decision: on {n} selection episodes (not the evaluation's) \
             its mean reward was {:.2} greedy against {:.2} sampled, collisions {} against {} \
             of difficult episodes.",
            g.reward_mean,
            s.reward_mean,
            pct(g.collision_rate),
            pct(s.collision_rate)
        ),
        _ => format!("H-ReIL {pick} at each decision, as the configuration says."),
    }
}

fn pct(x: f64) -> String {
    if x.is_finite() {
        format!("{:.1} %", 100.0 * x)
    } else {
        "—".into()
    }
}

/// Writes `out/results.json`.
pub fn write_results(
    out: &Path,
    config: &StudyConfig,
    outcome: &StudyOutcome,
) -> Result<(), StudyError> {
    let obj = |f: &dyn Fn(&ScenarioOutcome) -> serde_json::Value| -> serde_json::Value {
        outcome
            .scenarios
            .iter()
            .map(|s| (s.name.clone(), f(s)))
            .collect::<serde_json::Map<_, _>>()
            .into()
    };
    let doc = serde_json::json!({
        "scenarios": obj(&|s| serde_json::Value::Object(summaries(&s.results))),
        "experts": obj(&|s| serde_json::Value::Object(summaries(&s.experts))),
        "modes": obj(&|s| serde_json::to_value(mode_checks(s)).unwrap_or_default()),
        "claims": obj(&|s| serde_json::to_value(&s.claims).unwrap_or_default()),
        "decisions": obj(&|s| serde_json::to_value(&s.decision).unwrap_or_default()),
        "seed": config.seed,
        "config": config,
        "timings": outcome.timings,
        "seconds": outcome.seconds,
        "nearmiss_version": env!("CARGO_PKG_VERSION"),
    });
    nearmiss_output::write(
        &out.join("results.json"),
        &serde_json::to_vec_pretty(&doc).unwrap_or_default(),
    )?;
    Ok(())
}

/// The learned-modes-vs-experts table of one scenario (Markdown). A number that does not exist
/// (no episode completed, so no completion time) reads "—", with a note under the table.
pub fn modes_table(checks: &[ModeCheck]) -> String {
    let num = |x: f64, f: &dyn Fn(f64) -> String| if x.is_finite() { f(x) } else { "—".into() };
    let mut t = String::from(
        "| mode | expert collisions | learned collisions | Δ (pp) | expert time (s) | learned time (s) | Δ time | within bounds |\n|---|---|---|---|---|---|---|---|\n",
    );
    for c in checks {
        t.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} |\n",
            c.mode,
            pct(c.expert_collision_rate),
            pct(c.learned_collision_rate),
            num(c.collision_delta_pp, &|x| format!("{x:+.1}")),
            num(c.expert_completion_time, &|x| format!("{x:.2}")),
            num(c.learned_completion_time, &|x| format!("{x:.2}")),
            num(c.time_delta_pct, &|x| format!("{x:+.1} %")),
            if c.within_bounds { "yes" } else { "**no**" }
        ));
    }
    if checks
        .iter()
        .any(|c| !c.learned_completion_time.is_finite() || !c.expert_completion_time.is_finite())
    {
        t.push_str(
            "\n—: no evaluation episode reached the destination, so there is no completion \
             time (and the mode is not within bounds).\n",
        );
    }
    t
}

/// Writes `out/report.md`.
pub fn write_report(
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
        "{} scenarios; {} demonstration episodes per mode (per-scenario exceptions: {:?}); H-ReIL trained for {} high-level \
         steps (per-scenario exceptions: {:?}); {} held-out evaluation episodes per method \
         (mixed settings, the same episodes for every method and for the experts; their seed \
         is each scenario's `evaluation[0]` in the configuration below). Total wall time \
         {:.1} s.\n\n",
        outcome.scenarios.len(),
        config.demonstrations_per_mode,
        config.scenario_demonstrations,
        config.high_level.ppo.total_timesteps,
        config.high_level_timesteps,
        config.eval_episodes,
        outcome.seconds
    ));
    r.push_str(
        "Collision rate: over difficult-setting episodes. Completion time: over episodes that \
         reached the destination. Reward: mean ± half-width of the 95 % confidence interval.\n\n\
         Claims are judged on the paired episodes: reward by H-ReIL − best other method with a \
         95 % t interval (holds when ≥ 0 or the interval contains 0); collisions by an exact \
         McNemar test on the difficult episodes (holds when H-ReIL collides significantly \
         less, p < 0.05; *not testable* when neither method ever collides); completion time \
         against Timid on the episodes both completed (holds when the 95 % interval of the \
         difference lies below 0). *Contradicted*: the opposite is significant.\n\n",
    );
    let verdicts: Vec<Verdict> = outcome
        .scenarios
        .iter()
        .flat_map(|s| s.claims.iter().map(|c| c.verdict))
        .collect();
    let t = tally(&verdicts);
    let checks: Vec<(String, ModeCheck)> = outcome
        .scenarios
        .iter()
        .flat_map(|s| mode_checks(s).into_iter().map(|c| (s.name.clone(), c)))
        .collect();
    let outside: Vec<String> = checks
        .iter()
        .filter(|(_, c)| !c.within_bounds)
        .map(|(s, c)| format!("{s} {}", c.mode))
        .collect();
    r.push_str(&format!(
        "**The paper's claims: {} of {} hold, {} not testable, {} inconclusive, {} contradicted, \
         {} missing.** **Learned modes within the bounds of their experts (±{:.0} pp \
         collisions, ±{:.0} % time): {} of {}{}.**\n\n",
        t.holds,
        verdicts.len(),
        t.not_testable,
        t.inconclusive,
        t.contradicted,
        t.missing,
        100.0 * COLLISION_BOUND,
        100.0 * TIME_BOUND,
        checks.len() - outside.len(),
        checks.len(),
        if outside.is_empty() {
            String::new()
        } else {
            format!("; outside: {}", outside.join(", "))
        }
    ));
    for s in &outcome.scenarios {
        r.push_str(&format!("## {}\n\n", s.name));
        let modes: Vec<&str> = s.modes.iter().map(String::as_str).collect();
        r.push_str(&evaluation::markdown_table(&s.results, &modes));
        if let Some(d) = &s.decision {
            r.push_str(&format!("\n{}\n", decision_line(d)));
        }
        r.push_str("\nLearned modes against their experts (same episodes):\n\n");
        r.push_str(&modes_table(&mode_checks(s)));
        r.push_str("\nClaims:\n\n");
        for c in &s.claims {
            r.push_str(&format!(
                "- {} — {}: {} ({})\n",
                verdict_mark(c.verdict),
                c.claim,
                c.detail,
                c.test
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
    nearmiss_output::write(&out.join("report.md"), r.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mode_that_never_completes_reads_a_dash_not_nan() {
        let check = |learned_time: f64| ModeCheck {
            mode: "aggressive".into(),
            expert_collision_rate: 0.1,
            learned_collision_rate: 1.0,
            expert_completion_time: 8.0,
            learned_completion_time: learned_time,
            expert_success_rate: 0.9,
            learned_success_rate: 0.0,
            collision_delta_pp: 90.0,
            time_delta_pct: 100.0 * (learned_time / 8.0 - 1.0),
            within_bounds: false,
        };
        let t = modes_table(&[check(f64::NAN)]);
        assert!(!t.contains("NaN"), "{t}");
        assert!(t.contains("| 8.00 | — | — | **no** |"), "{t}");
        assert!(
            t.contains("no evaluation episode reached the destination"),
            "{t}"
        );
        let t = modes_table(&[check(8.8)]);
        assert!(t.contains("| 8.00 | 8.80 | +10.0 % | **no** |"), "{t}");
        assert!(!t.contains("reached the destination"), "{t}");
    }
}

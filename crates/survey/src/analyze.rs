//! The analysis of a survey's answers, as in the paper: each method's mean rating with a 95 %
//! interval, and H-ReIL against each other method by a two-sample test over ratings.
//!
//! **Who counts.** A participant is included when they answered every item of the survey and
//! gave the expected rating to every attention check. Completion is judged from the answers
//! themselves (not the stored completion time), so the rule is the same for any source of rows.
//!
//! **Unit of analysis.** Each rating, as the paper's two-sample t-test: Welch's test (no equal
//! variances assumed) and, as a check that does not lean on the 7-point scale being interval
//! data, the Mann–Whitney U test. Ratings of one participant are not independent; the
//! per-participant differences ([`Comparison::within_participant`]) are given as extra
//! information for that reason, not as the test.

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::design::{Item, Survey, HREIL};
use crate::stats::{mann_whitney, summary, welch, MannWhitney, Summary, Testable, Welch};
use crate::store::{AnswerRow, ParticipantRow};

/// The analysis of one survey (`analysis.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Analysis {
    /// The survey's id.
    pub survey: String,
    /// The survey's title.
    pub title: String,
    /// The scenario of its trajectories.
    pub scenario: String,
    /// The rating scale's bounds `(min, max)`.
    pub scale: (u8, u8),
    /// Who started, finished and was included.
    pub participants: Counts,
    /// Each excluded participant and why, ordered by id.
    pub exclusions: Vec<Exclusion>,
    /// Each method's ratings: [`HREIL`] first, then the others in the survey's order.
    pub methods: Vec<MethodRatings>,
    /// H-ReIL against each other method; empty when the survey has no H-ReIL trajectories.
    pub comparisons: Vec<Comparison>,
    /// Anything the reader should know (answers ignored, H-ReIL missing, …).
    pub notes: Vec<String>,
}

/// Participant counts.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    /// Participants who started (a participants row).
    pub started: usize,
    /// Those who answered every item.
    pub completed: usize,
    /// Those whose ratings are analysed: completed and passed every attention check.
    pub included: usize,
    /// Excluded for not finishing (or not consenting).
    pub excluded_incomplete: usize,
    /// Excluded for failing an attention check.
    pub excluded_attention: usize,
}

/// An excluded participant.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Exclusion {
    /// The participant's id.
    pub participant: String,
    /// Why.
    pub reason: ExclusionReason,
}

/// Why a participant is excluded.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ExclusionReason {
    /// They did not consent.
    NoConsent,
    /// They did not answer every item.
    Incomplete {
        /// Items answered.
        answered: usize,
        /// Items in the survey.
        total: usize,
    },
    /// They gave another rating than expected to at least one attention check.
    FailedAttention {
        /// Each failed check.
        checks: Vec<FailedCheck>,
    },
}

/// One failed attention check.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FailedCheck {
    /// The check's id.
    pub id: String,
    /// The rating that passes.
    pub expected: u8,
    /// The rating given.
    pub given: i64,
}

/// One method's ratings by the included participants.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodRatings {
    /// The method's name.
    pub method: String,
    /// How many trajectories of it the survey has.
    pub trajectories: usize,
    /// Count, mean, sd and 95 % t interval of its ratings.
    pub ratings: Summary,
}

/// H-ReIL against one other method.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// The method H-ReIL is compared with.
    pub method: String,
    /// Mean rating of H-ReIL minus that of `method`; `None` if either has no ratings.
    pub mean_difference: Option<f64>,
    /// Welch's two-sample t-test over ratings (H-ReIL first: t > 0 means H-ReIL rated higher).
    pub welch: Testable<Welch>,
    /// The Mann–Whitney U test over ratings (`u` is H-ReIL's).
    pub mann_whitney: Testable<MannWhitney>,
    /// Extra information, not the test: per included participant, their mean rating of
    /// H-ReIL minus their mean rating of `method`, summarised over participants.
    pub within_participant: Summary,
}

/// Analyses `answers` of `survey` by `participants` (see the module docs for the rules).
/// Answers of participants without a row, or to items not in the survey, are ignored and
/// counted in [`Analysis::notes`].
pub fn analyze(
    survey: &Survey,
    answers: &[AnswerRow],
    participants: &[ParticipantRow],
) -> Analysis {
    let mut notes = Vec::new();
    let known: HashMap<&str, &ParticipantRow> =
        participants.iter().map(|p| (p.id.as_str(), p)).collect();
    // Each participant's answers, by item id.
    let mut by_participant: BTreeMap<&str, HashMap<&str, i64>> = BTreeMap::new();
    let (mut unknown_participant, mut unknown_item) = (0, 0);
    for a in answers {
        if !known.contains_key(a.participant.as_str()) {
            unknown_participant += 1;
        } else if survey.item(&a.item).is_none() {
            unknown_item += 1;
        } else {
            by_participant
                .entry(a.participant.as_str())
                .or_default()
                .insert(a.item.as_str(), a.rating);
        }
    }
    if unknown_participant > 0 {
        notes.push(format!(
            "{unknown_participant} answers of participants who never started were ignored"
        ));
    }
    if unknown_item > 0 {
        notes.push(format!(
            "{unknown_item} answers to items not in the survey were ignored"
        ));
    }

    let total = survey.item_count();
    let mut exclusions = Vec::new();
    let mut included: Vec<&str> = Vec::new();
    let mut completed = 0;
    let mut sorted: Vec<&ParticipantRow> = participants.iter().collect();
    sorted.sort_by(|a, b| a.id.cmp(&b.id));
    let empty = HashMap::new();
    for p in sorted {
        let given = by_participant.get(p.id.as_str()).unwrap_or(&empty);
        let reason = if !p.consented {
            Some(ExclusionReason::NoConsent)
        } else if given.len() < total {
            Some(ExclusionReason::Incomplete {
                answered: given.len(),
                total,
            })
        } else {
            completed += 1;
            let checks: Vec<FailedCheck> = survey
                .attention_checks
                .iter()
                .filter_map(|c| {
                    let r = given[c.id.as_str()];
                    (r != i64::from(c.expected)).then(|| FailedCheck {
                        id: c.id.clone(),
                        expected: c.expected,
                        given: r,
                    })
                })
                .collect();
            (!checks.is_empty()).then_some(ExclusionReason::FailedAttention { checks })
        };
        match reason {
            Some(reason) => exclusions.push(Exclusion {
                participant: p.id.clone(),
                reason,
            }),
            None => included.push(p.id.as_str()),
        }
    }
    let excluded_attention = exclusions
        .iter()
        .filter(|e| matches!(e.reason, ExclusionReason::FailedAttention { .. }))
        .count();

    // Ratings per method, and per (participant, method) for the within-participant summary.
    let methods = survey.methods();
    let mut ratings: HashMap<&str, Vec<f64>> = HashMap::new();
    let mut per_participant: HashMap<(&str, &str), Vec<f64>> = HashMap::new();
    for p in &included {
        for (item, &r) in &by_participant[p] {
            if let Some(Item::Trajectory(t)) = survey.item(item) {
                ratings.entry(t.method.as_str()).or_default().push(r as f64);
                per_participant
                    .entry((p, t.method.as_str()))
                    .or_default()
                    .push(r as f64);
            }
        }
    }
    let none: Vec<f64> = Vec::new();
    let of = |m: &str| ratings.get(m).unwrap_or(&none);
    let summaries: Vec<MethodRatings> = methods
        .iter()
        .map(|m| MethodRatings {
            method: m.clone(),
            trajectories: survey
                .trajectories
                .iter()
                .filter(|t| &t.method == m)
                .count(),
            ratings: summary(of(m)),
        })
        .collect();

    let mut comparisons = Vec::new();
    if methods.iter().any(|m| m == HREIL) {
        let h = of(HREIL);
        for m in methods.iter().filter(|m| *m != HREIL) {
            let o = of(m);
            let mean_difference = match (summary(h).mean, summary(o).mean) {
                (Some(a), Some(b)) => Some(a - b),
                _ => None,
            };
            let diffs: Vec<f64> = included
                .iter()
                .filter_map(|p| {
                    let a = per_participant.get(&(*p, HREIL))?;
                    let b = per_participant.get(&(*p, m.as_str()))?;
                    Some(mean_of(a) - mean_of(b))
                })
                .collect();
            comparisons.push(Comparison {
                method: m.clone(),
                mean_difference,
                welch: welch(h, o),
                mann_whitney: mann_whitney(h, o),
                within_participant: summary(&diffs),
            });
        }
    } else {
        notes.push(format!(
            "the survey has no trajectories of method {HREIL:?}: nothing to compare against"
        ));
    }
    if included.is_empty() {
        notes.push("no participant is included: no ratings to analyse".into());
    }

    Analysis {
        survey: survey.id.clone(),
        title: survey.title.clone(),
        scenario: survey.scenario.clone(),
        scale: (survey.scale.min, survey.scale.max),
        participants: Counts {
            started: participants.len(),
            completed,
            included: included.len(),
            excluded_incomplete: exclusions.len() - excluded_attention,
            excluded_attention,
        },
        exclusions,
        methods: summaries,
        comparisons,
        notes,
    }
}

fn mean_of(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// Significance stars of a p-value: `***` below 0.001, `**` below 0.01, `*` below 0.05, else
/// `n.s.`.
pub fn stars(p: f64) -> &'static str {
    if p < 0.001 {
        "***"
    } else if p < 0.01 {
        "**"
    } else if p < 0.05 {
        "*"
    } else {
        "n.s."
    }
}

/// A p-value for people: four decimals, two significant digits in scientific notation below
/// 0.001, and "< 1e-16" below that (beyond double precision: the tails' numbers there are not
/// to be trusted digit for digit, and 0 would read as certainty).
pub fn format_p(p: f64) -> String {
    if p < 1e-16 {
        "< 1e-16".to_string()
    } else if p < 0.001 {
        format!("{p:.1e}")
    } else {
        format!("{p:.4}")
    }
}

/// The display name of a method (`hreil` → `H-ReIL`), as in every figure.
fn display(method: &str) -> String {
    nearmiss_figures::display_name(method)
}

fn opt(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(|| "n/a".to_string(), |v| format!("{v:.decimals$}"))
}

impl Analysis {
    /// A readable report: participants and exclusions, a table of the methods (n, mean, sd,
    /// 95 % CI), then each comparison (mean difference, Welch's t, df, p; Mann–Whitney U, z,
    /// p). Undefined values read "n/a" or "not testable: why", never NaN.
    pub fn to_text(&self) -> String {
        let mut out = String::new();
        let c = &self.participants;
        // Writing to a String cannot fail.
        let _ = writeln!(
            out,
            "Survey {} ({}): {}",
            self.survey, self.scenario, self.title
        );
        let _ = writeln!(
            out,
            "Participants: {} started, {} completed, {} included; excluded {} incomplete, {} failed an attention check",
            c.started, c.completed, c.included, c.excluded_incomplete, c.excluded_attention
        );
        for e in &self.exclusions {
            let why = match &e.reason {
                ExclusionReason::NoConsent => "did not consent".to_string(),
                ExclusionReason::Incomplete { answered, total } => {
                    format!("incomplete ({answered} of {total} items)")
                }
                ExclusionReason::FailedAttention { checks } => checks
                    .iter()
                    .map(|f| {
                        format!(
                            "failed {} (expected {}, gave {})",
                            f.id, f.expected, f.given
                        )
                    })
                    .collect::<Vec<_>>()
                    .join(", "),
            };
            let _ = writeln!(out, "  excluded {}: {why}", e.participant);
        }
        let _ = writeln!(
            out,
            "\nRatings ({}-{} scale), per method:",
            self.scale.0, self.scale.1
        );
        let _ = writeln!(
            out,
            "{:<14} {:>6} {:>6} {:>6}  95 % CI",
            "method", "n", "mean", "sd"
        );
        for m in &self.methods {
            let r = &m.ratings;
            let ci = r.ci95.map_or_else(
                || "undefined (fewer than 2 ratings)".to_string(),
                |(lo, hi)| format!("[{lo:.2}, {hi:.2}]"),
            );
            let _ = writeln!(
                out,
                "{:<14} {:>6} {:>6} {:>6}  {ci}",
                display(&m.method),
                r.n,
                opt(r.mean, 2),
                opt(r.sd, 2)
            );
        }
        if !self.comparisons.is_empty() {
            let _ = writeln!(
                out,
                "\nH-ReIL against each method (two-sample tests over ratings):"
            );
            let _ = writeln!(
                out,
                "{:<14} {:>9} {:>8} {:>8} {:>9} {:>4} {:>8} {:>7} {:>9} {:>4}",
                "vs", "mean diff", "Welch t", "df", "p", "", "U", "z", "p (MW)", ""
            );
        }
        for cmp in &self.comparisons {
            let welch = match &cmp.welch {
                Testable::Tested(w) => format!(
                    "{:>8.3} {:>8.1} {:>9} {:>4}",
                    w.t,
                    w.df,
                    format_p(w.p),
                    stars(w.p)
                ),
                Testable::NotTestable { .. } => format!("{:>32}", "not testable"),
            };
            let mw = match &cmp.mann_whitney {
                Testable::Tested(m) => format!(
                    "{:>8.1} {:>7.3} {:>9} {:>4}",
                    m.u,
                    m.z,
                    format_p(m.p),
                    stars(m.p)
                ),
                Testable::NotTestable { .. } => format!("{:>31}", "not testable"),
            };
            let diff = cmp
                .mean_difference
                .map_or_else(|| "n/a".to_string(), |d| format!("{d:+.2}"));
            let _ = writeln!(out, "{:<14} {diff:>9} {welch} {mw}", display(&cmp.method));
            if let Testable::NotTestable { reason } = &cmp.welch {
                let _ = writeln!(out, "  Welch not testable: {reason}");
            }
            if let Testable::NotTestable { reason } = &cmp.mann_whitney {
                let _ = writeln!(out, "  Mann-Whitney not testable: {reason}");
            }
            let w = &cmp.within_participant;
            if let (Some(m), Some((lo, hi))) = (w.mean, w.ci95) {
                let _ = writeln!(
                    out,
                    "  per participant (extra): mean difference {m:+.2} [{lo:+.2}, {hi:+.2}] over {} participants",
                    w.n
                );
            }
        }
        if !self.comparisons.is_empty() {
            let _ = writeln!(
                out,
                "(*** p < 0.001, ** p < 0.01, * p < 0.05; Mann-Whitney p by the normal approximation with tie and continuity corrections)"
            );
        }
        for n in &self.notes {
            let _ = writeln!(out, "Note: {n}");
        }
        out
    }
}

#[cfg(test)]
mod tests;

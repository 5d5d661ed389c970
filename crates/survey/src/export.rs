//! Files of the analysis: the answers as CSV, the analysis as JSON, the figure.

use std::path::{Path, PathBuf};

use crate::analyze::{format_p, stars, Analysis};

/// `p = 0.0080`, or `p < 1e-16` (no "= <").
fn p_equals(p: f64) -> String {
    let s = format_p(p);
    if s.starts_with('<') {
        format!("p {s}")
    } else {
        format!("p = {s}")
    }
}
use crate::design::{Item, Survey, HREIL};
use crate::stats::Testable;
use crate::store::AnswerRow;

/// File name stem of the figure written by [`write_figure`] (`ratings.png`, `ratings.svg`).
pub const FIGURE_STEM: &str = "ratings";

/// What went wrong writing an output of the analysis.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The file could not be written.
    #[error(transparent)]
    Write(#[from] nearmiss_output::OutputError),
    /// The figure could not be drawn or written.
    #[error(transparent)]
    Figure(#[from] nearmiss_figures::FigureError),
    /// Serialising the analysis failed (a bug).
    #[error("could not serialise the analysis: {0}")]
    Serialize(serde_json::Error),
    /// The directory for the figure could not be created.
    #[error("{}: {source}", path.display())]
    Dir {
        /// The directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

impl ExportError {
    /// Whether the user can fix it (exit 2): an unusable output path. A full disk or a
    /// drawing failure is ours (exit 1).
    pub fn is_user_error(&self) -> bool {
        match self {
            ExportError::Write(e) => e.is_user_error(),
            ExportError::Figure(e) => e.is_user_error(),
            ExportError::Serialize(_) => false,
            ExportError::Dir { source, .. } => nearmiss_output::io_is_user_error(source),
        }
    }
}

/// Writes [`csv_text`] to `path` atomically.
pub fn write_csv(path: &Path, survey: &Survey, answers: &[AnswerRow]) -> Result<(), ExportError> {
    nearmiss_output::write(path, csv_text(survey, answers).as_bytes())?;
    Ok(())
}

/// Every answer as CSV (one row per answer, with a header): `participant, item, kind, method,
/// episode, rating, answered_at`; `method` and `episode` are empty for attention checks and for
/// items the survey does not have. Readable by `pandas.read_csv`.
pub fn csv_text(survey: &Survey, answers: &[AnswerRow]) -> String {
    let mut out = String::from("participant,item,kind,method,episode,rating,answered_at\n");
    for a in answers {
        let (method, episode) = match survey.item(&a.item) {
            Some(Item::Trajectory(t)) => (t.method.as_str(), t.episode.to_string()),
            _ => ("", String::new()),
        };
        let fields = [
            field(&a.participant),
            field(&a.item),
            field(a.kind.as_str()),
            field(method),
            episode,
            a.rating.to_string(),
            field(&a.answered_at),
        ];
        out.push_str(&fields.join(","));
        out.push('\n');
    }
    out
}

/// A CSV field, quoted (RFC 4180) when it holds a comma, a quote or a line break.
fn field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Writes the analysis as pretty JSON (`analysis.json`), atomically.
pub fn write_json(path: &Path, analysis: &Analysis) -> Result<(), ExportError> {
    let mut bytes = serde_json::to_vec_pretty(analysis).map_err(ExportError::Serialize)?;
    bytes.push(b'\n');
    nearmiss_output::write(path, &bytes)?;
    Ok(())
}

/// Draws the paper's figure into `dir` (created if missing) as `ratings.png` and
/// `ratings.svg`: one bar per method at its mean rating with its 95 % interval, on the
/// survey's scale, and above each method compared with H-ReIL its Welch p-value and stars.
pub fn write_figure(dir: &Path, analysis: &Analysis) -> Result<(), ExportError> {
    std::fs::create_dir_all(dir).map_err(|source| ExportError::Dir {
        path: dir.to_path_buf(),
        source,
    })?;
    let bars: Vec<nearmiss_figures::RatingBar> = analysis
        .methods
        .iter()
        .map(|m| {
            let annotation = analysis
                .comparisons
                .iter()
                .find(|c| c.method == m.method)
                .map(|c| match &c.welch {
                    Testable::Tested(w) => format!("{} {}", stars(w.p), p_equals(w.p)),
                    Testable::NotTestable { .. } => "not testable".to_string(),
                });
            nearmiss_figures::RatingBar {
                name: m.method.clone(),
                mean: m.ratings.mean.unwrap_or(f64::NAN),
                ci95: m.ratings.ci95,
                n: m.ratings.n,
                annotation,
            }
        })
        .collect();
    let c = &analysis.participants;
    let title = format!(
        "{} ({} participants)",
        if analysis.title.is_empty() {
            &analysis.survey
        } else {
            &analysis.title
        },
        c.included
    );
    let reference = analysis
        .methods
        .iter()
        .any(|m| m.method == HREIL)
        .then(|| "vs H-ReIL: Welch t-test".to_string());
    nearmiss_figures::rating_bars(
        &nearmiss_figures::RatingChart {
            title,
            y_desc: "rating (mean ± 95 % CI)".into(),
            scale: (f64::from(analysis.scale.0), f64::from(analysis.scale.1)),
            note: reference,
        },
        &bars,
        &dir.join(FIGURE_STEM),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_fields_are_quoted_only_when_needed() {
        assert_eq!(field("t01"), "t01");
        assert_eq!(field("a,b"), "\"a,b\"");
        assert_eq!(field("say \"hi\""), "\"say \"\"hi\"\"\"");
        assert_eq!(field("two\nlines"), "\"two\nlines\"");
        assert_eq!(p_equals(0.25), "p = 0.2500");
        assert_eq!(p_equals(0.0), "p < 1e-16");
    }
}

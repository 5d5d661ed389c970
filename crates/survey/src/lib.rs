//! The H-ReIL paper's user study: "a test set that consists of 18 trajectories for each of
//! Aggressive, Timid, IL and H-ReIL … 49 subjects … evaluate how good the driving is on a
//! 7-point Likert scale … statistically significant with p < 0.005 (two-sample t-test)".
//!
//! - [`design`]: the survey file (`survey.json`): items, scale, texts, seed and secret;
//! - [`participant`]: participant ids, each participant's item order and completion code;
//! - [`store`]: the answers in SQLite (WAL, one committed transaction per answer), safe to
//!   share between a web server's threads;
//! - [`analyze`](mod@analyze): who is included, each method's mean rating with a 95 % interval,
//!   H-ReIL against each other method (Welch's t-test and Mann–Whitney U);
//! - [`stats`]: the tests themselves;
//! - [`export`]: the answers as CSV, the analysis as JSON, the figure.
//!
//! No web code and no CLI code live here: the server (crates/serve) and `nearmiss survey …`
//! call this crate.
//!
//! ```no_run
//! use nearmiss_survey::{analyze, ParticipantId, Store, Survey};
//! let survey = Survey::load("survey.json".as_ref())?;
//! let store = Store::open("answers.db".as_ref(), &survey)?;
//! let p = ParticipantId::parse("worker-17")?;
//! let progress = store.start(&survey, &p)?;
//! let order = survey.order(&p);
//! let item = &order[progress.next.unwrap_or(0)];
//! store.answer(&survey, &p, item.as_str(), 6)?;
//! let analysis = analyze(&survey, &store.answers()?, &store.participants()?);
//! print!("{}", analysis.to_text());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![warn(missing_docs)]

pub mod analyze;
pub mod design;
pub mod export;
pub mod participant;
pub mod stats;
pub mod store;

pub use analyze::{
    analyze, Analysis, Comparison, Counts, Exclusion, ExclusionReason, MethodRatings,
};
pub use design::{
    generate_secret, AttentionCheck, DesignError, Item, ItemKind, Scale, Survey, Trajectory, HREIL,
};
pub use export::{csv_text, write_csv, write_figure, write_json, ExportError};
pub use participant::{BadParticipantId, ItemId, ParticipantId};
pub use stats::{MannWhitney, Summary, Testable, Welch};
pub use store::{AnswerRow, ParticipantRow, Progress, Store, StoreError};

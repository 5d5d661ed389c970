//! Errors of collection and reading.

use std::path::PathBuf;

/// Everything that can go wrong collecting or reading demonstrations.
#[derive(Debug, thiserror::Error)]
pub enum DemosError {
    /// The requested mode is not one of the scenario's.
    #[error("unknown mode {mode:?} for scenario {scenario}; expected one of: {}", valid.join(", "))]
    UnknownMode {
        /// Scenario name.
        scenario: String,
        /// Mode asked for.
        mode: String,
        /// The scenario's mode names.
        valid: Vec<String>,
    },
    /// A bad collection option.
    #[error("invalid collection options: {0}")]
    InvalidOptions(String),
    /// The environment refused a step (a policy produced a NaN action).
    #[error("episode {episode}: {source}")]
    Env {
        /// Episode index.
        episode: u64,
        /// What the environment said.
        #[source]
        source: nearmiss_scenarios::EnvError,
    },
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The Parquet library failed (on reading: the file is truncated, corrupt or not Parquet).
    #[error("{}: not a readable demonstrations Parquet file (truncated or corrupt?): {source}", path.display())]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: parquet::errors::ParquetError,
    },
    /// The Parquet decoder failed outright (it panicked) on a corrupt file.
    #[error("{}: not a readable demonstrations Parquet file (the Parquet decoder failed: {message}); the file is corrupt: re-collect it", path.display())]
    Undecodable {
        /// The file.
        path: PathBuf,
        /// What the decoder said.
        message: String,
    },
    /// Building or decoding Arrow data failed.
    #[error("{}: {source}", path.display())]
    Arrow {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: arrow_schema::ArrowError,
    },
    /// The data file has no sidecar next to it.
    #[error("{}: missing sidecar {} (it is written next to the data file by `nearmiss collect`)", data.display(), sidecar.display())]
    MissingSidecar {
        /// The data file.
        data: PathBuf,
        /// Where the sidecar was looked for.
        sidecar: PathBuf,
    },
    /// The sidecar is not valid JSON of the expected form.
    #[error("{}: not a valid demonstrations sidecar: {source}", path.display())]
    BadSidecar {
        /// The sidecar file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: serde_json::Error,
    },
    /// The sidecar has a format this reader does not know.
    #[error("{}: unsupported sidecar format {format:?} version {version} (this reader knows {:?} version {})", path.display(), crate::FORMAT, crate::FORMAT_VERSION)]
    UnsupportedFormat {
        /// The sidecar file.
        path: PathBuf,
        /// Its `format`.
        format: String,
        /// Its `format_version`.
        version: u32,
    },
    /// The sidecar predates the data checksum (format version 1): its data cannot be verified.
    #[error("{}: written by an older nearmiss (sidecar format version 1) without a checksum of the data, so the data cannot be verified; re-collect it with `nearmiss collect` (the same seed gives the same episodes)", path.display())]
    Unverifiable {
        /// The sidecar file.
        path: PathBuf,
    },
    /// A value in the data is outside what the sidecar allows (an action outside the bounds, a
    /// non-finite observation).
    #[error("{}: column {column}, row {row} (episode {episode}, step {step}): {value:?} {expected}", path.display())]
    BadValue {
        /// The data file.
        path: PathBuf,
        /// The column.
        column: String,
        /// The row, from 0.
        row: u64,
        /// The row's episode.
        episode: u64,
        /// The row's step.
        step: u32,
        /// The value found.
        value: f32,
        /// What was expected instead.
        expected: String,
    },
    /// The data file and its sidecar disagree, or the data file is inconsistent.
    #[error("{}: does not match its sidecar: {what}", path.display())]
    Mismatch {
        /// The data file.
        path: PathBuf,
        /// What differs.
        what: String,
    },
}

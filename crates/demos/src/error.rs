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
    /// An output could not be written (or must not be replaced).
    #[error(transparent)]
    Write(#[from] nearmiss_output::OutputError),
    /// The Parquet library failed (on reading: the file is truncated, corrupt or not Parquet).
    #[error("{}: not a readable demonstrations Parquet file (truncated or corrupt?): {source}", path.display())]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: parquet::errors::ParquetError,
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
    /// The data file and its sidecar disagree, or the data file is inconsistent.
    #[error("{}: does not match its sidecar: {what}", path.display())]
    Mismatch {
        /// The data file.
        path: PathBuf,
        /// What differs.
        what: String,
    },
}

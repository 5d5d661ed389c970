//! Errors of the learners.

/// Why training, saving or loading failed.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// The training data cannot be used.
    #[error("bad training data: {0}")]
    Data(String),
    /// The loss became NaN or infinite.
    #[error("training diverged in epoch {epoch} (non-finite loss); lower the learning rate")]
    Diverged {
        /// The epoch.
        epoch: usize,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A model or checkpoint file is corrupt or does not fit.
    #[error("{path}: {message}")]
    Mismatch {
        /// The file.
        path: String,
        /// What does not fit.
        message: String,
    },
}

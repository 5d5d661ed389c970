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

impl LearnError {
    /// Whether the user's input caused the error (exit 2): unusable data, a learning rate that
    /// diverges, a model or checkpoint file that does not fit, a path that cannot be used. A
    /// full disk is not.
    pub fn is_user_error(&self) -> bool {
        match self {
            LearnError::Data(_) | LearnError::Diverged { .. } | LearnError::Mismatch { .. } => true,
            LearnError::Io { source, .. } => io_is_user_error(source),
        }
    }
}

/// Whether an I/O error on a path the user named is the user's to fix: the same rule as
/// `nearmiss_sim::io_is_user_error` (copied: this crate does not depend on the simulator). A
/// full disk or a hardware error is not the user's.
pub fn io_is_user_error(e: &std::io::Error) -> bool {
    use std::io::ErrorKind as K;
    matches!(
        e.kind(),
        K::NotFound
            | K::PermissionDenied
            | K::AlreadyExists
            | K::IsADirectory
            | K::NotADirectory
            | K::DirectoryNotEmpty
            | K::ReadOnlyFilesystem
            | K::InvalidFilename
            | K::InvalidInput
            | K::InvalidData
            | K::Unsupported
    )
}

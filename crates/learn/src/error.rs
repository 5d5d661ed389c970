//! Errors of the learners.

/// Why training, saving or loading failed.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// The training data cannot be used.
    #[error("bad training data: {0}")]
    Data(String),
    /// A branch has too few groups (episodes) for the validation split: every branch needs
    /// training and validation samples, or its card has no validation L1.
    #[error("branch {branch} has {groups} groups of samples; the validation split needs at least {needed} per branch")]
    TooFewGroups {
        /// The branch.
        branch: usize,
        /// Its distinct groups.
        groups: usize,
        /// Groups needed ([`crate::imitation::groups_needed`]).
        needed: usize,
    },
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

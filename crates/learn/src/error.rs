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
    /// An output could not be written (or must not be replaced).
    #[error(transparent)]
    Write(#[from] nearmiss_output::OutputError),
    /// `--resume` with other inputs than the run began with.
    #[error("{path}: the run was made with other inputs; resume with the same inputs, or start a new run elsewhere without --resume:\n  {}", differences.join("\n  "))]
    ResumeMismatch {
        /// The checkpoint.
        path: String,
        /// Each input that differs, as "name: was X, now Y".
        differences: Vec<String>,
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
            LearnError::Data(_)
            | LearnError::Diverged { .. }
            | LearnError::Mismatch { .. }
            | LearnError::ResumeMismatch { .. }
            | LearnError::TooFewGroups { .. } => true,
            LearnError::Write(e) => e.is_user_error(),
            LearnError::Io { source, .. } => nearmiss_output::io_is_user_error(source),
        }
    }
}

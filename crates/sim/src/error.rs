//! Errors of the simulator's setters, and the rule by which every nearmiss crate tells a
//! user's I/O mistake (exit 2) from an internal failure (exit 1).

/// A value the simulator refuses: it would turn the state into NaN or infinity.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A control component is NaN or infinite.
    #[error(
        "the control (steering {steering}, acceleration {acceleration}) must be finite numbers"
    )]
    NonFiniteControl {
        /// Steering given, radians.
        steering: f64,
        /// Acceleration given, m/s².
        acceleration: f64,
    },
}

impl SimError {
    /// Whether the caller's input caused the error (all of these are refused inputs).
    pub fn is_user_error(&self) -> bool {
        match self {
            SimError::NonFiniteControl { .. } => true,
        }
    }
}

/// Whether an I/O error on a path the user named is the user's to fix (exit 2): the path does
/// not exist, is not allowed, is a directory, lies on a read-only file system, … A full disk,
/// an exhausted quota, a hardware error or anything unrecognised is not (exit 1): the input was
/// fine, the machine failed.
///
/// One rule for every crate: the others call this (crates that do not depend on the simulator
/// keep a copy that points here).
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Error, ErrorKind};

    #[test]
    fn io_errors_split_into_user_and_machine() {
        for k in [
            ErrorKind::NotFound,
            ErrorKind::PermissionDenied,
            ErrorKind::ReadOnlyFilesystem,
        ] {
            assert!(io_is_user_error(&Error::from(k)), "{k:?}");
        }
        for k in [
            ErrorKind::StorageFull,
            ErrorKind::QuotaExceeded,
            ErrorKind::Other,
        ] {
            assert!(!io_is_user_error(&Error::from(k)), "{k:?}");
        }
        // ENOSPC as the OS reports it.
        assert!(!io_is_user_error(&Error::from_raw_os_error(28)));
    }
}

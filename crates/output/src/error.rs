//! What can go wrong writing an output.

use std::path::{Path, PathBuf};

/// An output that could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The path names no file (empty, `..`, or ending in `/`).
    #[error("{0}: not a file path")]
    NotAFilePath(PathBuf),
    /// The target exists and is not a regular file.
    #[error("{}{} is {kind}; nearmiss writes only regular files (choose a file path)", path.display(), target.as_ref().map(|t| format!(" (a link to {})", t.display())).unwrap_or_default())]
    NotRegular {
        /// The path given.
        path: PathBuf,
        /// Where its symlinks lead, if anywhere else.
        target: Option<PathBuf>,
        /// What it is ("a character device", "a directory", …).
        kind: &'static str,
    },
    /// The target is a read-only regular file.
    #[error("{0} is read-only; pass --force to replace it, or choose another path")]
    ReadOnly(PathBuf),
    /// The disk is full.
    #[error("no space left on the device writing {0}")]
    NoSpace(PathBuf),
    /// Another I/O error.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory concerned.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
}

impl OutputError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        if is_no_space(&source) {
            return Self::NoSpace(path.to_path_buf());
        }
        Self::Io {
            path: path.display().to_string(),
            source,
        }
    }

    /// Whether the user can fix it (a path that must not be replaced, a missing or read-only
    /// directory); a full disk or another failure of the system is not the user's.
    pub fn is_user_error(&self) -> bool {
        match self {
            Self::NotAFilePath(_) | Self::NotRegular { .. } | Self::ReadOnly(_) => true,
            Self::NoSpace(_) => false,
            Self::Io { source, .. } => io_is_user_error(source),
        }
    }
}

/// Whether an I/O error on a path the user named is the user's to fix (exit 2): the path does
/// not exist, is not allowed, is a directory, lies on a read-only file system, … A full disk,
/// an exhausted quota, a hardware error or anything unrecognised is not (exit 1): the input was
/// fine, the machine failed.
///
/// One rule for every crate.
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

fn is_no_space(e: &std::io::Error) -> bool {
    e.kind() == std::io::ErrorKind::StorageFull || e.kind() == std::io::ErrorKind::QuotaExceeded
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

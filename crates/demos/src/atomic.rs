//! Atomic output: a temporary file in the target's directory, renamed over the target when
//! complete and removed if anything fails first (including a panic).

use crate::DemosError;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// A temporary file that disappears unless [`TempFile::persist`] is called.
pub(crate) struct TempFile {
    path: PathBuf,
    kept: bool,
}

impl TempFile {
    /// Creates `.NAME.PID.N.tmp` next to `target`.
    pub(crate) fn create_for(target: &Path) -> Result<(Self, File), DemosError> {
        let io = |source| DemosError::Io {
            path: target.to_path_buf(),
            source,
        };
        let dir = match target.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        let name = target.file_name().ok_or_else(|| {
            io(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "not a file path",
            ))
        })?;
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let path = dir.join(format!(
            ".{}.{}.{n}.tmp",
            name.to_string_lossy(),
            std::process::id()
        ));
        let file = File::create(&path).map_err(|source| DemosError::Io {
            path: path.clone(),
            source,
        })?;
        Ok((Self { path, kept: false }, file))
    }

    /// The temporary path.
    #[cfg(test)]
    pub(crate) fn path(&self) -> &Path {
        &self.path
    }

    /// Renames the temporary file to `target`.
    pub(crate) fn persist(mut self, target: &Path) -> Result<(), DemosError> {
        std::fs::rename(&self.path, target).map_err(|source| DemosError::Io {
            path: target.to_path_buf(),
            source,
        })?;
        self.kept = true;
        Ok(())
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if !self.kept {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn dropped_temp_files_vanish_and_persisted_ones_replace_the_target() {
        let dir =
            std::env::temp_dir().join(format!("nearmiss-demos-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let target = dir.join("x.bin");
        std::fs::write(&target, b"old").unwrap();
        let (t, mut f) = TempFile::create_for(&target).unwrap();
        f.write_all(b"new").unwrap();
        let tmp = t.path().to_path_buf();
        drop(t);
        assert!(!tmp.exists());
        assert_eq!(std::fs::read(&target).unwrap(), b"old");
        let (t, mut f) = TempFile::create_for(&target).unwrap();
        f.write_all(b"new").unwrap();
        drop(f);
        t.persist(&target).unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"new");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

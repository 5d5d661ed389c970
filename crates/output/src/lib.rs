//! Output files, written one way by every command and by the Python package.
//!
//! A write goes to a temporary file beside its target (`.NAME.nearmiss-PID-N.tmp`), is synced,
//! and is renamed over the target only when complete, so a reader never sees half a file. What
//! the rename would replace is checked first:
//! - a symlink is followed: the file it points to is written, the link stays;
//! - devices, FIFOs, sockets and directories are refused ([`OutputError::NotRegular`]) — a
//!   rename would replace `/dev/null` itself with a regular file;
//! - a read-only regular file is refused unless [`set_force`] was called (`--force`);
//! - a replaced file keeps its permissions.
//!
//! Temporary files disappear when their writer is dropped without [`AtomicFile::commit`]
//! (errors, panics), when the process gets SIGINT or SIGTERM (after [`clean_up_on_signals`]),
//! and — for those a `kill -9` left behind — when the next write to the same target, or
//! [`clean_stale`] on a directory, finds that the process that made them is gone.
//!
//! Several files that belong together (weights and their metadata, data and its sidecar) are
//! committed as one unit by writing last a manifest that names the others' [`sha256`] hashes;
//! the reader checks them.

mod clean;
mod error;
mod hash;
mod target;

pub use clean::{clean_stale, clean_up_on_signals};
pub use error::{io_is_user_error, OutputError};
pub use hash::{sha256, sha256_file};

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

static FORCE: AtomicBool = AtomicBool::new(false);
static COUNTER: AtomicU64 = AtomicU64::new(0);

/// Allows replacing read-only files (the CLI's `--force`). Devices, FIFOs and directories are
/// refused regardless.
pub fn set_force(force: bool) {
    FORCE.store(force, Ordering::Relaxed);
}

/// Writes `bytes` to `path` atomically (see the crate's documentation).
pub fn write(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    let mut file = AtomicFile::create(path)?;
    file.write_all(bytes)
        .map_err(|source| OutputError::io(file.temp_path(), source))?;
    file.commit()
}

/// Checks, without writing, that `path` could be written: its target is a regular file (or
/// absent) that may be replaced, in an existing directory. Commands call it for every output
/// before long work, so a bad `--out` fails at once rather than after an hour.
pub fn check_writable(path: &Path) -> Result<PathBuf, OutputError> {
    let target = target::resolve(path, FORCE.load(Ordering::Relaxed))?;
    let dir = target::parent_dir(&target);
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => Ok(target),
        Ok(_) => Err(OutputError::io(
            dir,
            std::io::Error::new(std::io::ErrorKind::NotADirectory, "not a directory"),
        )),
        Err(source) => Err(OutputError::io(dir, source)),
    }
}

/// A file being written: a temporary file beside the target, renamed over it by
/// [`AtomicFile::commit`] and removed if dropped first.
pub struct AtomicFile {
    target: PathBuf,
    temp: PathBuf,
    file: Option<BufWriter<File>>,
    committed: bool,
}

impl AtomicFile {
    /// Starts writing `path`: resolves symlinks, refuses targets that must not be replaced,
    /// removes stale temporary files of the same target and creates a new one.
    pub fn create(path: &Path) -> Result<Self, OutputError> {
        let target = target::resolve(path, FORCE.load(Ordering::Relaxed))?;
        clean::remove_stale_for(&target);
        let temp = clean::temp_path_for(&target, COUNTER.fetch_add(1, Ordering::Relaxed));
        let file = File::options()
            .write(true)
            .create_new(true)
            .open(&temp)
            .map_err(|source| OutputError::io(&temp, source))?;
        clean::register(&temp);
        Ok(Self {
            target,
            temp,
            file: Some(BufWriter::with_capacity(1 << 20, file)),
            committed: false,
        })
    }

    /// The file that will be replaced (symlinks resolved).
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// The temporary file being written.
    pub fn temp_path(&self) -> &Path {
        &self.temp
    }

    /// Flushes, syncs and renames the temporary file over the target.
    pub fn commit(mut self) -> Result<(), OutputError> {
        let temp = self.temp.clone();
        let writer = self.file.take().expect("an uncommitted file is open");
        let file = writer
            .into_inner()
            .map_err(|e| OutputError::io(&temp, e.into_error()))?;
        file.sync_all()
            .map_err(|source| OutputError::io(&temp, source))?;
        drop(file);
        // Re-checked: the target may have changed while we wrote.
        let force = FORCE.load(Ordering::Relaxed);
        let target = target::resolve(&self.target, force)?;
        if let Some(mode) = target::permissions_of(&target) {
            std::fs::set_permissions(&temp, mode)
                .map_err(|source| OutputError::io(&temp, source))?;
        }
        std::fs::rename(&temp, &target).map_err(|source| OutputError::io(&target, source))?;
        self.committed = true;
        clean::unregister(&temp);
        Ok(())
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.file.as_mut().expect("open").write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.as_mut().expect("open").flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if !self.committed {
            drop(self.file.take());
            let _ = std::fs::remove_file(&self.temp);
            clean::unregister(&self.temp);
        }
    }
}

#[cfg(test)]
mod tests;

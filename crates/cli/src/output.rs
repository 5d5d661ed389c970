//! Writing output files atomically (a temporary file in the same directory, then a rename), so
//! an interrupted run never leaves a half-written file behind. The implementation is the
//! learners' (`nearmiss_learn::checkpoint::write_atomically`), shared so there is one.

use anyhow::Result;
use std::path::Path;

/// Writes `bytes` to `path` atomically.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(nearmiss_learn::checkpoint::write_atomically(path, bytes)?)
}

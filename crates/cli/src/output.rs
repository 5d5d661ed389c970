//! Output files go through `nearmiss_output` (atomic, never replacing what is not a regular
//! file); this is the binary's spelling of it.

use anyhow::Result;
use std::path::Path;

/// Writes `bytes` to `path` atomically.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(nearmiss_output::write(path, bytes)?)
}

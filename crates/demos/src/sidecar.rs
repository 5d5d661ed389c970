//! The JSON sidecar: what a demonstrations file contains and where it came from.
//!
//! It is written next to the data file as `FILE.parquet.json` (the data file's whole name plus
//! `.json`, so `*.parquet` globs never pick it up), and the same JSON is embedded in the
//! Parquet footer under the key [`METADATA_KEY`], so that a reader can tell a file from a
//! stale or foreign sidecar.
//!
//! The sidecar (only the file next to the data, not the embedded copy, which cannot hold a
//! hash of the file it is part of) also records the data file's size and SHA-256
//! ([`DataChecksum`]). `collect` writes the sidecar last, after the data file is in place, so
//! the sidecar commits the pair: a data file whose sidecar names another hash is corrupt, was
//! replaced, or lost its own sidecar, and is refused. Sidecars of format version 1 have no
//! hash; they are refused with a message to re-collect (collection is deterministic, so the
//! same command gives the same episodes), since their data cannot be verified.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Key of the sidecar copy in the Parquet file's key-value metadata.
pub const METADATA_KEY: &str = "nearmiss.demos";

/// The sidecar of a demonstrations file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sidecar {
    /// Always [`crate::FORMAT`].
    pub format: String,
    /// The writer's format version ([`crate::FORMAT_VERSION`]).
    pub format_version: u32,
    /// Version of nearmiss that wrote the file.
    pub nearmiss_version: String,
    /// The scenario the episodes were run in.
    pub scenario: ScenarioInfo,
    /// Master seed: episode k's draws derive from (seed, scenario name, k).
    pub seed: u64,
    /// The demonstrating mode's name.
    pub mode: String,
    /// Its index in `modes` (the `mode_index` column).
    pub mode_index: u32,
    /// All the scenario's mode names, in index order.
    pub modes: Vec<String>,
    /// How settings were chosen: `mixed`, `difficult` or `easy`.
    pub setting: String,
    /// Number of episodes (ids `0..episodes`).
    pub episodes: u64,
    /// Number of rows (low-level steps).
    pub rows: u64,
    /// The observation layout.
    pub observation: ObservationInfo,
    /// The action.
    pub action: ActionInfo,
    /// Every column of the file, in order.
    pub columns: Vec<String>,
    /// Episodes per row group (the last one may hold fewer).
    pub chunk_episodes: u64,
    /// Compression codec of the data pages.
    pub compression: String,
    /// The policy that drove, when it was not the demonstrating mode's expert (`nearmiss collect
    /// --driver`): the rows then hold the states that policy visited, labelled with the
    /// expert's actions (DAgger). Absent for plain expert demonstrations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub driver: Option<String>,
    /// Size and SHA-256 of the data file. Required in the sidecar file; absent from the copy
    /// embedded in the Parquet footer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data: Option<DataChecksum>,
}

/// What the data file must hash to.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataChecksum {
    /// Size of the data file, bytes.
    pub bytes: u64,
    /// SHA-256 of the data file's bytes, 64 lowercase hex digits.
    pub sha256: String,
}

/// Lowercase hex of a SHA-256 digest.
pub fn sha256_hex(digest: &[u8]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// A writer that hashes what passes through it (the data file as it is written, so that it is
/// not read back).
pub(crate) struct HashingWriter<W> {
    inner: W,
    hasher: sha2::Sha256,
    bytes: u64,
}

impl<W> HashingWriter<W> {
    pub(crate) fn new(inner: W) -> Self {
        use sha2::Digest;
        Self {
            inner,
            hasher: sha2::Sha256::new(),
            bytes: 0,
        }
    }

    /// The inner writer and the checksum of everything written.
    pub(crate) fn finish(self) -> (W, DataChecksum) {
        use sha2::Digest;
        let sum = DataChecksum {
            bytes: self.bytes,
            sha256: sha256_hex(&self.hasher.finalize()),
        };
        (self.inner, sum)
    }
}

impl<W: std::io::Write> std::io::Write for HashingWriter<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        use sha2::Digest;
        let n = self.inner.write(buf)?;
        self.hasher.update(&buf[..n]);
        self.bytes += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// The checksum of the file at `path` (hashed by `nearmiss_output`, the one file hasher).
pub(crate) fn checksum_file(path: &Path) -> std::io::Result<DataChecksum> {
    let bytes = std::fs::metadata(path)?.len();
    let sha256 = nearmiss_output::sha256_file(path)?;
    Ok(DataChecksum { bytes, sha256 })
}

/// Where the scenario came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioInfo {
    /// Scenario name.
    pub name: String,
    /// `builtin:NAME` or the path it was loaded from.
    pub origin: String,
    /// FNV-1a (64-bit) of the scenario's TOML text, 16 hex digits.
    pub source_fnv1a64: String,
    /// The scenario's TOML text.
    pub source: String,
    /// Step length, seconds.
    pub dt: f64,
    /// Horizon, seconds.
    pub horizon: f64,
}

/// The observation layout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObservationInfo {
    /// The scenario's component names, in layout order.
    pub components: Vec<String>,
    /// The column holding each component (the component's name, or `obs.NAME` when the name
    /// is one of the fixed columns — only `t` can be).
    pub columns: Vec<String>,
}

/// The low-level action.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionInfo {
    /// Action columns: `steer` (radians), `accel` (m/s²).
    pub names: Vec<String>,
    /// Lower bounds, in the same order.
    pub low: Vec<f64>,
    /// Upper bounds, in the same order.
    pub high: Vec<f64>,
}

/// Where the sidecar of `data` lives: `data` with `.json` appended to its file name.
pub fn sidecar_path(data: &Path) -> PathBuf {
    let mut s = data.as_os_str().to_os_string();
    s.push(".json");
    PathBuf::from(s)
}

/// FNV-1a, 64-bit (the scenarios crate's, so there is one).
pub use nearmiss_scenarios::rng::fnv1a64;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sidecar_path_appends_json() {
        assert_eq!(
            sidecar_path(Path::new("d/a.parquet")),
            PathBuf::from("d/a.parquet.json")
        );
        assert_eq!(sidecar_path(Path::new("a")), PathBuf::from("a.json"));
    }

    #[test]
    fn hashing_writer_agrees_with_hashing_the_file() {
        use std::io::Write;
        let path = std::env::temp_dir().join(format!("nearmiss-sha-{}", std::process::id()));
        let mut w = HashingWriter::new(std::fs::File::create(&path).unwrap());
        w.write_all(b"abc").unwrap();
        let (_, sum) = w.finish();
        // FIPS 180-2's test vector for "abc".
        assert_eq!(
            sum.sha256,
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert_eq!(sum, checksum_file(&path).unwrap());
        assert_eq!(sum.bytes, 3);
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn fnv_known_values() {
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
    }
}

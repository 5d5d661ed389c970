//! The JSON sidecar: what a demonstrations file contains and where it came from.
//!
//! It is written next to the data file as `FILE.parquet.json` (the data file's whole name plus
//! `.json`, so `*.parquet` globs never pick it up), and the same JSON is embedded in the
//! Parquet footer under the key [`METADATA_KEY`], so that a reader can tell a file from a
//! stale or foreign sidecar.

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
    fn fnv_known_values() {
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
    }
}

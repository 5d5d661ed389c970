//! Human demonstrations in a study (`nearmiss reproduce --human-demonstrations SCENARIO=DIR`):
//! a scenario's modes are trained on the files people drove (`nearmiss serve`'s drive page)
//! instead of on its experts' demonstrations. The files are named in the run's configuration
//! with their SHA-256, so a resume with other files is refused.

use crate::pipeline::StudyError;
use nearmiss_demos::read_sidecar;
use nearmiss_scenarios::Scenario;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A demonstrations file given to a study.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GivenFile {
    /// The data file.
    pub path: PathBuf,
    /// Its SHA-256 as its sidecar records it (checked again when the study reads it).
    pub sha256: String,
}

/// The demonstrations of `scenario` in `dir` (or `dir/SCENARIO/`), by mode: every `.parquet`
/// whose sidecar names the scenario. Every mode needs at least one file.
pub fn human_files(
    scenario: &Scenario,
    dir: &Path,
) -> Result<BTreeMap<String, Vec<GivenFile>>, StudyError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| StudyError::Io {
            path: path.display().to_string(),
            source,
        }
    };
    let nested = dir.join(scenario.name());
    let root = if nested.is_dir() {
        nested
    } else {
        dir.to_path_buf()
    };
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&root)
        .map_err(io(&root))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "parquet") && p.is_file())
        .collect();
    paths.sort();
    let mut by_mode: BTreeMap<String, Vec<GivenFile>> = BTreeMap::new();
    for p in paths {
        let side = read_sidecar(&p)?;
        if side.scenario.name != scenario.name() {
            continue;
        }
        let sha256 = side.data.map(|d| d.sha256).unwrap_or_default();
        by_mode
            .entry(side.mode)
            .or_default()
            .push(GivenFile { path: p, sha256 });
    }
    let missing: Vec<&str> = scenario
        .spec
        .modes
        .iter()
        .map(|m| m.name.as_str())
        .filter(|m| !by_mode.contains_key(*m))
        .collect();
    if !missing.is_empty() {
        return Err(StudyError::Output(format!(
            "{}: no demonstrations of {} for mode(s) {}; drive them on nearmiss serve's drive page",
            root.display(),
            scenario.name(),
            missing.join(", ")
        )));
    }
    Ok(by_mode)
}

/// Checks that every given file is still the one recorded (its sidecar's checksum).
pub fn check_given(files: &BTreeMap<String, Vec<GivenFile>>) -> Result<(), StudyError> {
    for f in files.values().flatten() {
        let side = read_sidecar(&f.path)?;
        let now = side.data.map(|d| d.sha256).unwrap_or_default();
        if now != f.sha256 {
            return Err(StudyError::Output(format!(
                "{} has changed since the study started (SHA-256 {} then, {} now); start a new study",
                f.path.display(),
                f.sha256,
                now
            )));
        }
    }
    Ok(())
}

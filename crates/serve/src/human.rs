//! Human demonstrations: the episodes people drive on the drive page, kept as demonstrations
//! files that `nearmiss train-il` reads unchanged.
//!
//! Each (scenario, mode, person) has its own episodes — episode k of the seed
//! `SeedPlan(master).seed(human-demonstrations, scenario, human_index(person, mode))` — and two
//! files in `DIR/<scenario>/`:
//! - `<mode>-<person>.actions.jsonl`, the source of truth: one line per finished episode, the
//!   actions the environment applied, appended and synced to disk before the page is told the
//!   episode was saved;
//! - `<mode>-<person>.parquet` (+ its `.json` sidecar, driver `human`, the person's id), rebuilt
//!   after every episode by [`nearmiss_demos::collect_playback`], which re-simulates the logged
//!   actions: the environment is deterministic, so the rows are those of the episodes driven,
//!   written by the same code as an expert's, and a replay that diverges is refused.
//!
//! A line cut short by a crash (no newline: it was never acknowledged) is dropped at the next
//! save; a malformed complete line is refused with its file and line.

use crate::error::{Result, ServeError};
use nearmiss_demos::{collect_playback, CollectConfig, Playback};
use nearmiss_scenarios::seeds::{human_index, Purpose, SeedPlan};
use nearmiss_scenarios::{Scenario, SettingChoice};
use nearmiss_sim::Control;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The `driver` recorded in the sidecar of human demonstrations.
pub const HUMAN_DRIVER: &str = "human";

/// Where human demonstrations go.
#[derive(Debug)]
pub struct HumanStore {
    dir: PathBuf,
    master_seed: u64,
    /// Saves one at a time: appending and rebuilding a file must not interleave.
    lock: Mutex<()>,
}

/// One logged episode (a line of the actions log).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoggedEpisode {
    /// Episode index within the person's episodes of the mode.
    pub episode: u64,
    /// Their master seed.
    pub seed: u64,
    /// The scenario's name.
    pub scenario: String,
    /// The demonstrated mode.
    pub mode: String,
    /// The person's anonymous id.
    pub person: String,
    /// (steer, accel) applied at every step.
    pub actions: Vec<[f64; 2]>,
}

/// A driven episode to save.
#[derive(Clone, Debug)]
pub struct HumanEpisode {
    /// The scenario.
    pub scenario: Arc<Scenario>,
    /// The demonstrated mode's index.
    pub mode: usize,
    /// The person's anonymous id.
    pub person: String,
    /// The episode index it was driven as.
    pub episode: u64,
    /// The actions applied, one per step.
    pub actions: Vec<Control>,
}

/// What a save wrote.
#[derive(Clone, Debug, Serialize)]
pub struct Saved {
    /// The demonstrations file.
    pub data: PathBuf,
    /// Episodes in it.
    pub episodes: u64,
    /// Rows (steps) in it.
    pub rows: u64,
}

/// `name` with anything but `[A-Za-z0-9_-]` replaced, for file names.
fn file_safe(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Checks an anonymous person id: 1–64 of `[A-Za-z0-9_-]`.
pub fn check_person(person: &str) -> Result<()> {
    let ok = (1..=64).contains(&person.len())
        && person
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(ServeError::BadRequest(format!(
            "person id {person:?}: expected 1 to 64 letters, digits, '-' or '_'"
        )))
    }
}

impl HumanStore {
    /// Demonstrations under `dir`; episodes derive from `master_seed`.
    pub fn new(dir: PathBuf, master_seed: u64) -> Self {
        Self {
            dir,
            master_seed,
            lock: Mutex::new(()),
        }
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The master seed of `person`'s episodes of `mode`.
    pub fn seed(&self, scenario: &Scenario, person: &str, mode: usize) -> u64 {
        SeedPlan::new(self.master_seed).seed(
            Purpose::HumanDemonstrations,
            scenario.episodes_of(),
            human_index(person, mode),
        )
    }

    /// The demonstrations file and the actions log of (scenario, mode, person).
    pub fn paths(&self, scenario: &Scenario, mode: usize, person: &str) -> (PathBuf, PathBuf) {
        let dir = self.dir.join(file_safe(scenario.name()));
        let stem = format!(
            "{}-{}",
            file_safe(&scenario.spec.modes[mode].name),
            file_safe(person)
        );
        (
            dir.join(format!("{stem}.parquet")),
            dir.join(format!("{stem}.actions.jsonl")),
        )
    }

    /// The index of the next episode `person` drives in `mode`: the number saved.
    pub fn next_episode(&self, scenario: &Scenario, mode: usize, person: &str) -> Result<u64> {
        let (_, log) = self.paths(scenario, mode, person);
        Ok(read_log(&log)?.0.len() as u64)
    }

    /// Appends `ep` to its log (synced) and rebuilds its demonstrations file. Refused when
    /// another session of the same person and mode saved episode `ep.episode` first.
    pub fn save(&self, ep: &HumanEpisode) -> Result<Saved> {
        let _guard = self.lock.lock().unwrap_or_else(|p| p.into_inner());
        let s = &ep.scenario;
        check_person(&ep.person)?;
        let (data, log) = self.paths(s, ep.mode, &ep.person);
        let (mut logged, complete_bytes) = read_log(&log)?;
        if logged.len() as u64 != ep.episode {
            return Err(ServeError::Conflict(format!(
                "episode {} was driven but {} episodes are saved: another session of person {} \
                 saved one meanwhile; this episode is not kept",
                ep.episode,
                logged.len(),
                ep.person
            )));
        }
        let seed = self.seed(s, &ep.person, ep.mode);
        let line = LoggedEpisode {
            episode: ep.episode,
            seed,
            scenario: s.name().to_string(),
            mode: s.spec.modes[ep.mode].name.clone(),
            person: ep.person.clone(),
            actions: ep
                .actions
                .iter()
                .map(|a| [a.steering, a.acceleration])
                .collect(),
        };
        let dir = log.parent().unwrap_or(Path::new("."));
        std::fs::create_dir_all(dir).map_err(|source| ServeError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        append_line(&log, complete_bytes, &line)?;
        logged.push(line);

        let playback = Playback {
            driver: HUMAN_DRIVER.to_string(),
            person: Some(ep.person.clone()),
            episodes: logged
                .iter()
                .map(|l| l.actions.iter().map(|&[s, a]| Control::new(s, a)).collect())
                .collect(),
        };
        let config = CollectConfig {
            setting: SettingChoice::Mixed,
            ..CollectConfig::new(ep.mode, seed, logged.len() as u64)
        };
        let summary = collect_playback(s, &config, &playback, &data)?;
        Ok(Saved {
            data,
            episodes: summary.sidecar.episodes,
            rows: summary.sidecar.rows,
        })
    }
}

/// The complete lines of a log and the byte length they take (a torn last line excluded).
fn read_log(path: &Path) -> Result<(Vec<LoggedEpisode>, u64)> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((Vec::new(), 0)),
        Err(source) => {
            return Err(ServeError::Io {
                path: path.to_path_buf(),
                source,
            })
        }
    };
    let complete = text.rfind('\n').map_or(0, |i| i + 1);
    let mut out = Vec::new();
    for (k, line) in text[..complete].lines().enumerate() {
        let ep: LoggedEpisode = serde_json::from_str(line).map_err(|e| ServeError::Input {
            path: path.to_path_buf(),
            message: format!(
                "line {}: expected a logged episode ({{\"episode\", \"seed\", \"actions\", …}}): {e}",
                k + 1
            ),
        })?;
        if ep.episode != k as u64 {
            return Err(ServeError::Input {
                path: path.to_path_buf(),
                message: format!(
                    "line {}: episode {} where {k} was expected",
                    k + 1,
                    ep.episode
                ),
            });
        }
        out.push(ep);
    }
    Ok((out, complete as u64))
}

/// Appends one line after the first `keep` bytes (dropping a torn line) and syncs it.
fn append_line(path: &Path, keep: u64, line: &LoggedEpisode) -> Result<()> {
    let io = |source| ServeError::Io {
        path: path.to_path_buf(),
        source,
    };
    if let Ok(meta) = std::fs::symlink_metadata(path) {
        if !meta.file_type().is_file() {
            return Err(ServeError::Input {
                path: path.to_path_buf(),
                message: "is not a regular file; refusing to write to it".into(),
            });
        }
    }
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(path)
        .map_err(io)?;
    f.set_len(keep).map_err(io)?;
    let mut bytes = serde_json::to_vec(line).expect("a logged episode serialises");
    bytes.push(b'\n');
    use std::io::Seek;
    f.seek(std::io::SeekFrom::Start(keep)).map_err(io)?;
    f.write_all(&bytes).map_err(io)?;
    f.sync_all().map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nearmiss_scenarios::{run_episode, Env};

    fn driven(s: &Arc<Scenario>, seed: u64, episode: u64, mode: usize) -> Vec<Control> {
        let mut env = Env::new(Arc::clone(s), SettingChoice::Mixed);
        let mut expert = s.expert(mode);
        let mut actions = Vec::new();
        run_episode(&mut env, &mut expert, seed, episode, |r| {
            actions.push(r.outcome.info.applied)
        })
        .unwrap();
        actions
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("nearmiss-human-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// Two saved episodes make a demonstrations file of two episodes that reads back; a torn
    /// line is dropped; a stale episode index is refused.
    #[test]
    fn saved_episodes_become_a_demonstrations_file() {
        let dir = tmp("save");
        let store = HumanStore::new(dir.clone(), 7);
        let s = Arc::new(Scenario::builtin("merge").unwrap().unwrap());
        let person = "p-1";
        let seed = store.seed(&s, person, 0);
        for episode in 0..2 {
            assert_eq!(store.next_episode(&s, 0, person).unwrap(), episode);
            let ep = HumanEpisode {
                scenario: Arc::clone(&s),
                mode: 0,
                person: person.into(),
                episode,
                actions: driven(&s, seed, episode, 0),
            };
            let saved = store.save(&ep).unwrap();
            assert_eq!(saved.episodes, episode + 1);
        }
        let (data, log) = store.paths(&s, 0, person);
        let demos = nearmiss_demos::read_demos(&data).unwrap();
        assert!(demos.rows() > 10);
        let sidecar = nearmiss_demos::read_sidecar(&data).unwrap();
        assert_eq!(sidecar.driver.as_deref(), Some(HUMAN_DRIVER));
        assert_eq!(sidecar.person.as_deref(), Some(person));
        // A crash mid-append leaves a torn line: it is not an episode.
        let mut f = std::fs::OpenOptions::new().append(true).open(&log).unwrap();
        f.write_all(b"{\"episode\":2,\"se").unwrap();
        drop(f);
        assert_eq!(store.next_episode(&s, 0, person).unwrap(), 2);
        // Episode 1 again (another tab): refused, nothing lost.
        let stale = HumanEpisode {
            scenario: Arc::clone(&s),
            mode: 0,
            person: person.into(),
            episode: 1,
            actions: driven(&s, seed, 1, 0),
        };
        assert!(matches!(store.save(&stale), Err(ServeError::Conflict(_))));
        let third = HumanEpisode {
            episode: 2,
            actions: driven(&s, seed, 2, 0),
            ..stale
        };
        assert_eq!(store.save(&third).unwrap().episodes, 3);
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn person_ids_are_checked() {
        assert!(check_person("abc_D-9").is_ok());
        for bad in ["", "../x", "a b", &"x".repeat(65)] {
            assert!(check_person(bad).is_err(), "{bad:?}");
        }
    }
}

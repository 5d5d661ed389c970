//! Replays of recorded episodes (`eval/recordings.json`, written by `nearmiss reproduce` and
//! `nearmiss eval --record N`), re-simulated step by step.
//!
//! A recording holds the episode's identity (scenario source, seed, index) and the ego's
//! applied actions; the environment is deterministic and its random processes are keyed by
//! (episode, process, step) — common random numbers — so playing those actions again gives
//! every frame, observation, visibility flag and reward of the original. The replay checks the
//! ego's recorded path as it goes and reports the first step that differs (a recording made by
//! another version of the simulator or scenario), rather than showing a different episode.

use crate::error::{Result, ServeError};
use crate::frame::{frame_of, options_for, split, Frame, Scene};
use nearmiss_hreil::evaluation::{Recording, Recordings, RECORDINGS_FORMAT};
use nearmiss_scenarios::{Env, Scenario, SettingChoice};
use nearmiss_sim::Control;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// How far the replayed ego may stray from the recorded one, metres: the simulator is
/// deterministic, so anything but rounding means another episode.
const PATH_TOLERANCE: f64 = 1e-6;

/// The largest recordings file read, bytes.
const MAX_RECORDINGS_BYTES: u64 = 512 << 20;

/// One recordings file and its scenario.
#[derive(Debug)]
pub struct RecordingSet {
    /// Where it was found, relative to the run directory it was given with.
    pub label: String,
    /// Its content.
    pub recordings: Recordings,
    /// Its scenario, built from the recorded source.
    pub scenario: Arc<Scenario>,
}

/// Reads and checks a recordings file.
pub fn load(path: &Path, label: String) -> Result<RecordingSet> {
    let input = |message: String| ServeError::Input {
        path: path.to_path_buf(),
        message,
    };
    let meta = std::fs::metadata(path).map_err(|source| ServeError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if meta.len() > MAX_RECORDINGS_BYTES {
        return Err(input(format!(
            "{} bytes, more than the {MAX_RECORDINGS_BYTES} a replay reads",
            meta.len()
        )));
    }
    let bytes = std::fs::read(path).map_err(|source| ServeError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let recordings: Recordings = serde_json::from_slice(&bytes).map_err(|e| {
        input(format!(
            "line {}, column {}: expected recorded episodes (nearmiss eval --record): {e}",
            e.line(),
            e.column()
        ))
    })?;
    if recordings.format != RECORDINGS_FORMAT {
        return Err(input(format!(
            "format {:?}, expected {RECORDINGS_FORMAT:?}",
            recordings.format
        )));
    }
    let scenario = Scenario::from_source(&recordings.source, &recordings.origin)?;
    Ok(RecordingSet {
        label,
        recordings,
        scenario: Arc::new(scenario),
    })
}

/// Every `recordings*.json` under `run` (itself, or at most three directories down), sorted.
pub fn find(run: &Path) -> Result<Vec<PathBuf>> {
    fn walk(dir: &Path, depth: u32, out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            // Never follow links: only what is in the run directory is served.
            let Ok(ft) = e.file_type() else { continue };
            if ft.is_dir() && depth > 0 {
                walk(&p, depth - 1, out);
            } else if ft.is_file() {
                let name = e.file_name().to_string_lossy().into_owned();
                if name.starts_with("recordings") && name.ends_with(".json") {
                    out.push(p);
                }
            }
        }
    }
    if run.is_file() {
        return Ok(vec![run.to_path_buf()]);
    }
    if !run.is_dir() {
        return Err(ServeError::Input {
            path: run.to_path_buf(),
            message: "no such run directory or recordings file".into(),
        });
    }
    let mut out = Vec::new();
    walk(run, 3, &mut out);
    out.sort();
    Ok(out)
}

/// A replayed episode: the scene once, a frame per step (frame 0 is the reset).
#[derive(Clone, Debug, Serialize)]
pub struct Replay {
    /// The scenario.
    pub scenario: String,
    /// The method that drove.
    pub method: String,
    /// The episode index.
    pub episode: u64,
    /// Its setting.
    pub setting: String,
    /// The observation's component names.
    pub components: Vec<String>,
    /// The mode names.
    pub modes: Vec<String>,
    /// The still picture.
    pub scene: Scene,
    /// Every step.
    pub frames: Vec<Frame>,
    /// The step at which the ego collided, if it did.
    pub collision_step: Option<u32>,
    /// The first step whose replayed ego differs from the recorded one (a recording from
    /// another version), if any.
    pub diverged_at: Option<u32>,
}

/// Re-simulates `rec` (one of `set`'s recordings, driven by `method`).
pub fn replay(set: &RecordingSet, method: &str, rec: &Recording) -> Replay {
    let s = &set.scenario;
    let setting = match set.recordings.setting.as_str() {
        "difficult" => SettingChoice::Difficult,
        "easy" => SettingChoice::Easy,
        _ => SettingChoice::Mixed,
    };
    let mut env = Env::new(Arc::clone(s), setting);
    let episode = rec.summary.episode;
    env.reset_episode(set.recordings.seed, episode);
    let opts = options_for(env.world());
    let (scene, _) = split(env.world(), &opts);
    let mut frames = vec![frame_of(&env, &opts, 0, 0.0, None, false)];
    let (mut collision_step, mut diverged_at) = (None, None);
    for (k, step) in rec.steps.iter().enumerate() {
        if env.is_done() {
            diverged_at.get_or_insert(k as u32);
            break;
        }
        let Ok(out) = env.step(Control::new(step.steer, step.accel)) else {
            diverged_at.get_or_insert(k as u32);
            break;
        };
        let n = k as u32 + 1;
        let i = out.info;
        if (i.ego.x - step.x).abs() > PATH_TOLERANCE || (i.ego.y - step.y).abs() > PATH_TOLERANCE {
            diverged_at.get_or_insert(n);
        }
        if i.collision {
            collision_step.get_or_insert(n);
        }
        frames.push(frame_of(&env, &opts, n, out.reward, Some(step.mode), true));
    }
    Replay {
        scenario: s.name().to_string(),
        method: method.to_string(),
        episode,
        setting: rec.summary.setting.clone(),
        components: s.component_names().to_vec(),
        modes: set.recordings.modes.clone(),
        scene,
        frames,
        collision_step,
        diverged_at,
    }
}

/// A recordings file as the replay page lists it.
#[derive(Clone, Debug, Serialize)]
pub struct Listing {
    /// Its index (the id in the replay URLs).
    pub id: usize,
    /// Where it was found.
    pub label: String,
    /// The scenario.
    pub scenario: String,
    /// The episodes' seed, as text (a u64 does not survive a JavaScript number).
    pub seed: String,
    /// Methods with recordings.
    pub methods: Vec<String>,
    /// The recorded episodes: index, setting, and per method (in `methods` order) whether it
    /// collided and its time.
    pub episodes: Vec<ListedEpisode>,
}

/// One recorded episode in a [`Listing`].
#[derive(Clone, Debug, Serialize)]
pub struct ListedEpisode {
    /// Episode index.
    pub episode: u64,
    /// `difficult` or `easy`.
    pub setting: String,
    /// Per method: collided.
    pub collision: Vec<Option<bool>>,
    /// Per method: simulated time, seconds.
    pub time: Vec<Option<f64>>,
}

/// The listing of `set`, as file `id`.
pub fn listing(id: usize, set: &RecordingSet) -> Listing {
    let r = &set.recordings;
    let methods: Vec<String> = r.methods.keys().cloned().collect();
    let mut episodes: Vec<u64> = r
        .methods
        .values()
        .flat_map(|v| v.iter().map(|x| x.summary.episode))
        .collect();
    episodes.sort_unstable();
    episodes.dedup();
    let episodes = episodes
        .into_iter()
        .map(|e| {
            let of = |m: &String| r.methods[m].iter().find(|x| x.summary.episode == e);
            let setting = methods
                .iter()
                .find_map(|m| of(m).map(|x| x.summary.setting.clone()))
                .unwrap_or_default();
            ListedEpisode {
                episode: e,
                setting,
                collision: methods
                    .iter()
                    .map(|m| of(m).map(|x| x.summary.collision))
                    .collect(),
                time: methods
                    .iter()
                    .map(|m| of(m).map(|x| x.summary.time))
                    .collect(),
            }
        })
        .collect();
    Listing {
        id,
        label: set.label.clone(),
        scenario: r.scenario.clone(),
        seed: r.seed.to_string(),
        methods,
        episodes,
    }
}

/// Episode `episode` of `method` in `set`.
pub fn find_recording<'a>(
    set: &'a RecordingSet,
    method: &str,
    episode: u64,
) -> Result<&'a Recording> {
    set.recordings
        .methods
        .get(method)
        .ok_or_else(|| ServeError::NotFound(format!("no method {method:?} in {}", set.label)))?
        .iter()
        .find(|r| r.summary.episode == episode)
        .ok_or_else(|| {
            ServeError::NotFound(format!(
                "episode {episode} of {method} is not recorded in {}",
                set.label
            ))
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nearmiss_hreil::evaluation::{self, EvalConfig, Models};

    fn recorded(name: &str) -> RecordingSet {
        let s = Arc::new(Scenario::builtin(name).unwrap().unwrap());
        let models = Models::default();
        let names = vec![
            "aggressive".to_string(),
            "timid".to_string(),
            "random".to_string(),
        ];
        let methods = evaluation::methods(&s, &models, &names).unwrap();
        let cfg = EvalConfig {
            episodes: 6,
            seed: 21,
            setting: SettingChoice::Mixed,
            decision_steps: None,
            record: 6,
            decision: None,
        };
        let results = evaluation::evaluate(&s, &models, &methods, &cfg).unwrap();
        let r = Recordings::of(&s, cfg.seed, cfg.setting, &results);
        // Through JSON, as the file is read.
        let r: Recordings = serde_json::from_slice(&serde_json::to_vec(&r).unwrap()).unwrap();
        let scenario = Arc::new(Scenario::from_source(&r.source, &r.origin).unwrap());
        RecordingSet {
            label: name.into(),
            recordings: r,
            scenario,
        }
    }

    /// Re-simulating the recorded actions gives the recorded episode: the same path (checked at
    /// every step), the same length and the same ending.
    #[test]
    fn a_replay_is_the_recorded_episode() {
        for name in ["merge", "cross-traffic", "unprotected-turn"] {
            let set = recorded(name);
            for (method, recs) in &set.recordings.methods {
                for rec in recs {
                    let r = replay(&set, method, rec);
                    assert_eq!(
                        r.diverged_at, None,
                        "{name} {method} episode {}",
                        rec.summary.episode
                    );
                    assert_eq!(r.frames.len(), rec.steps.len() + 1);
                    assert_eq!(r.collision_step.is_some(), rec.summary.collision);
                    assert!(r.frames.last().unwrap().done);
                    let modes: Vec<Option<usize>> = r.frames[1..].iter().map(|f| f.mode).collect();
                    let recorded: Vec<Option<usize>> =
                        rec.steps.iter().map(|s| Some(s.mode)).collect();
                    assert_eq!(modes, recorded);
                }
            }
        }
    }

    /// A recording whose actions were changed is flagged where it departs, not shown as if it
    /// were the episode.
    #[test]
    fn a_tampered_recording_is_flagged_where_it_diverges() {
        let set = recorded("halting-car");
        let mut rec = set.recordings.methods["aggressive"][0].clone();
        rec.steps[3].accel -= 1.0;
        let r = replay(&set, "aggressive", &rec);
        assert_eq!(r.diverged_at, Some(4));
    }
}

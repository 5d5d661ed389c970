//! Demonstration files → the low-level networks: reads and checks `nearmiss collect` files
//! into a training set and trains on it with `nearmiss_hreil::low_level` (which knows nothing
//! of the file format).

use nearmiss_demos::{fnv1a64, read_demos, read_images, Demos, DemosError};
use nearmiss_hreil::camera_model::{self, CameraCard, CameraTrainSummary};
use nearmiss_hreil::low_level::{self, mismatch, DataFile, ModelError, TrainSummary};
use nearmiss_learn::camera_imitation::{CameraDataset, CameraLayers};
use nearmiss_learn::{Dataset, Progress, TrainConfig};
use nearmiss_scenarios::Scenario;
use std::path::{Path, PathBuf};

/// Why training from demonstration files failed.
#[derive(Debug, thiserror::Error)]
pub enum ImitationError {
    /// A demonstration file could not be read.
    #[error(transparent)]
    Demos(#[from] DemosError),
    /// The data does not fit, or training or writing the model failed.
    #[error(transparent)]
    Model(#[from] ModelError),
}

/// Checks that a demonstration file belongs to `scenario`; returns its mode index.
fn check_demos(demos: &Demos, path: &Path, scenario: &Scenario) -> Result<usize, ModelError> {
    let p = path.display().to_string();
    let sc = &demos.sidecar;
    if sc.scenario.name != scenario.name() {
        return Err(mismatch(
            &p,
            format!(
                "demonstrations of scenario {:?}, not {:?}",
                sc.scenario.name,
                scenario.name()
            ),
        ));
    }
    if sc.observation.components != scenario.component_names() {
        return Err(mismatch(
            &p,
            format!(
                "observation layout {:?} differs from the scenario's {:?}",
                sc.observation.components,
                scenario.component_names()
            ),
        ));
    }
    // The cameras (the network reads the state only for now, but images of other cameras
    // would not be this scenario's data).
    let cameras = nearmiss_demos::cameras_of(scenario);
    if sc.cameras != cameras {
        let describe = |cs: &[nearmiss_demos::CameraInfo]| {
            cs.iter()
                .map(|c| format!("{} ({} {:?})", c.name, c.kind, c.shape))
                .collect::<Vec<_>>()
        };
        return Err(mismatch(
            &p,
            format!(
                "collected with cameras {:?}, the scenario's are {:?} (or their specs differ: field of view, mount, detector)",
                describe(&sc.cameras),
                describe(&cameras)
            ),
        ));
    }
    // The reader checked the actions against the sidecar's bounds; those must be this
    // scenario's (a file collected from an edited copy with wider bounds is not).
    let b = scenario.spec.action;
    let bounds = [
        b.steering.lo,
        b.acceleration.lo,
        b.steering.hi,
        b.acceleration.hi,
    ];
    let recorded: Vec<f64> = sc
        .action
        .low
        .iter()
        .chain(&sc.action.high)
        .copied()
        .collect();
    if recorded != bounds {
        return Err(mismatch(
            &p,
            format!(
                "collected with action bounds {:?}..{:?}, the scenario's are [{}, {}]..[{}, {}]",
                sc.action.low, sc.action.high, bounds[0], bounds[1], bounds[2], bounds[3]
            ),
        ));
    }
    scenario.spec.mode_index(&sc.mode).ok_or_else(|| {
        mismatch(
            &p,
            format!(
                "mode {:?} is not one of the scenario's modes {:?}",
                sc.mode,
                scenario.spec.mode_names()
            ),
        )
    })
}

/// Reads demonstration files into one training set (each row's branch is its file's mode, or
/// 0 for the plain network) and describes the files for the model card.
pub fn read_training_data(
    scenario: &Scenario,
    data: &[PathBuf],
    plain: bool,
) -> Result<(Dataset, Vec<DataFile>), ImitationError> {
    let mut ds = Dataset {
        inputs: scenario.layout.len(),
        outputs: 2,
        ..Default::default()
    };
    let mut files = Vec::new();
    for (k, path) in data.iter().enumerate() {
        let demos = read_demos(path)?;
        let mode = check_demos(&demos, path, scenario)?;
        let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
            path: path.display().to_string(),
            source,
        })?;
        files.push(DataFile {
            path: path.display().to_string(),
            fnv1a64: format!("{:016x}", fnv1a64(&bytes)),
            mode: demos.sidecar.mode.clone(),
            rows: demos.rows() as u64,
            episodes: demos.sidecar.episodes,
        });
        ds.x.extend_from_slice(&demos.observations);
        ds.y.extend_from_slice(&demos.actions);
        let branch = if plain { 0 } else { mode as u8 };
        ds.branch.extend(std::iter::repeat_n(branch, demos.rows()));
        // Episodes of different files are different groups for the validation split.
        ds.group
            .extend(demos.episode.iter().map(|&e| ((k as u64) << 40) | e));
        ds.keyframe.extend(keyframes(&demos, scenario));
    }
    Ok((ds, files))
}

/// A keyframe's steering differs from the step before by more than this share of the steering
/// range (0.1 rad in the built-in scenarios): the onset of a lane change or a turn.
const KEYFRAME_STEERING: f64 = 0.1;

/// Which rows of `demos` are keyframes: each episode's first step, where the expert takes the
/// decision the rest of the episode follows from (Merge's aggressive expert cuts in then or
/// waits), and each step whose steering jumps (`KEYFRAME_STEERING`). Acceleration changes do
/// not count: the experts switch between accelerating and braking every few steps to keep a
/// headway, which would make a quarter of Merge's aggressive samples keyframes.
fn keyframes<'a>(demos: &'a Demos, scenario: &Scenario) -> impl Iterator<Item = bool> + 'a {
    let b = scenario.spec.action.steering;
    let jump = (KEYFRAME_STEERING * (b.hi - b.lo)) as f32;
    (0..demos.rows()).map(move |r| {
        r == 0
            || demos.episode[r] != demos.episode[r - 1]
            || (demos.action(r)[0] - demos.action(r - 1)[0]).abs() > jump
    })
}

/// Reads demonstration files of a scenario with cameras into a camera training set: the state
/// part as [`read_training_data`] reads it, and every camera's images of the same rows.
pub fn read_camera_training_data(
    scenario: &Scenario,
    data: &[PathBuf],
    plain: bool,
) -> Result<(CameraDataset, Vec<DataFile>), ImitationError> {
    let (state, files) = read_training_data(scenario, data, plain)?;
    let cameras: Vec<CameraCard> = scenario.cameras.iter().map(CameraCard::of).collect();
    let mut pixels = vec![Vec::new(); cameras.len()];
    for path in data {
        for (c, out) in cameras.iter().zip(&mut pixels) {
            let images = read_images(path, &c.name)?;
            out.extend_from_slice(&images.data);
        }
    }
    Ok((
        CameraDataset {
            state,
            images: cameras.iter().map(CameraCard::image).collect(),
            pixels,
        },
        files,
    ))
}

/// Trains the branched network (or, with `plain`, the IL baseline) on demonstration files and
/// writes the model directory `out`.
#[allow(clippy::too_many_arguments)]
pub fn train_low_level(
    scenario: &Scenario,
    data: &[PathBuf],
    out: &Path,
    plain: bool,
    config: &TrainConfig,
    resume: bool,
    on_progress: impl FnMut(Progress),
) -> Result<TrainSummary, ImitationError> {
    if data.is_empty() {
        return Err(mismatch(
            out.display().to_string(),
            "no demonstration files given (--data)",
        )
        .into());
    }
    let (ds, files) = read_training_data(scenario, data, plain)?;
    Ok(low_level::train_low_level(
        scenario,
        &ds,
        files,
        out,
        plain,
        config,
        resume,
        on_progress,
    )?)
}

impl ImitationError {
    /// Whether the user's input caused the error (exit 2).
    pub fn is_user_error(&self) -> bool {
        match self {
            ImitationError::Demos(e) => e.is_user_error(),
            ImitationError::Model(e) => e.is_user_error(),
        }
    }
}

/// Trains the camera network (or, with `plain`, its IL baseline) on demonstration files of a
/// scenario with cameras and writes the model directory `out`.
#[allow(clippy::too_many_arguments)]
pub fn train_camera_low_level(
    scenario: &Scenario,
    data: &[PathBuf],
    out: &Path,
    plain: bool,
    config: &TrainConfig,
    layers: &CameraLayers,
    resume: bool,
    on_progress: impl FnMut(Progress),
) -> Result<CameraTrainSummary, ImitationError> {
    if data.is_empty() {
        return Err(mismatch(
            out.display().to_string(),
            "no demonstration files given (--data)",
        )
        .into());
    }
    let (ds, files) = read_camera_training_data(scenario, data, plain)?;
    Ok(camera_model::train_camera_low_level(
        scenario,
        &ds,
        files,
        out,
        plain,
        config,
        layers,
        resume,
        on_progress,
    )?)
}

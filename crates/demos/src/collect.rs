//! Collecting expert demonstrations to Parquet.
//!
//! Episodes run in parallel on the current rayon pool, a chunk of
//! [`CollectConfig::chunk_episodes`] episodes at a time. Within a chunk, groups of
//! [`GROUP_EPISODES`] consecutive episodes share one environment and one policy object, exactly
//! as [`nearmiss_scenarios::run_episodes`] groups them, so the episodes are the ones
//! `nearmiss run` sees. A writer thread encodes the finished chunks, in episode order, one row
//! group per chunk, while the next chunk is being simulated; at most three chunks are in memory
//! at once whatever the number of episodes. Chunk and group boundaries depend only on the
//! configuration, never on the thread count, so the file is byte-identical for any number of
//! threads.
//!
//! **With cameras** (a scenario whose observation has images, e.g. `merge-camera`), every row
//! also carries each camera's image, tens of kilobytes, so a chunk of episodes no longer fits
//! in memory (100 Merge episodes are 1.3 GB of RGB). Those collections stream instead: the
//! groups run one after another on the calling thread (the same groups, environments and
//! policies as above), and every [`batch_rows`](ImageLayout::batch_rows) rows (about
//! [`BATCH_IMAGE_BYTES`] of images) are handed to the writer thread, which encodes and
//! compresses them on the other core; the writer closes a row group every
//! [`row_group_rows`](ImageLayout::row_group_rows) rows (about [`ROW_GROUP_IMAGE_BYTES`] of
//! images). What is in memory at once is bounded whatever the number of episodes: three
//! batches (being filled, queued, being encoded) and the open row group's compressed pages,
//! that is at most 3 × [`BATCH_IMAGE_BYTES`] + [`ROW_GROUP_IMAGE_BYTES`] of images (one row
//! more when a single row is larger), plus the state columns of those rows.
//!
//! With a *driver* ([`Driver`]), another policy (a learned mode) drives and the mode's expert,
//! fed the same observations, labels every step with the action it would have taken: the data
//! of a DAgger iteration (Ross et al. 2011). The `steer` and `accel` columns then hold the
//! expert's labels, not the applied actions.
//!
//! The data file and its sidecar are written through [`nearmiss_output`] (temporary files
//! renamed into place only when complete), the sidecar last: it records the data file's
//! SHA-256 (computed while writing), so a data file is only ever accepted beside the sidecar
//! written for it.

use crate::schema::{self, SETTINGS};
use crate::sidecar::{
    self, ActionInfo, HashingWriter, ObservationInfo, ScenarioInfo, Sidecar, METADATA_KEY,
};
use crate::{DemosError, FORMAT, FORMAT_VERSION, FORMAT_VERSION_WITHOUT_CAMERAS};
use arrow_array::types::UInt8Type;
use arrow_array::{
    ArrayRef, BinaryArray, BooleanArray, DictionaryArray, Float32Array, Float64Array, RecordBatch,
    StringArray, UInt32Array, UInt64Array, UInt8Array,
};
use arrow_buffer::{Buffer, OffsetBuffer};
use arrow_schema::{DataType, SchemaRef};
use nearmiss_output::AtomicFile;
use nearmiss_scenarios::rng::Rng;
use nearmiss_scenarios::rng::{episode_rng, Process};
use nearmiss_scenarios::{
    run_episode, Env, Expert, Observation, Policy, Scenario, Setting, SettingChoice,
};
use nearmiss_sim::Control;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, Encoding, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use parquet::schema::types::ColumnPath;
use rayon::prelude::*;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc::sync_channel;
use std::sync::Arc;

/// Episodes that share one environment and policy object, as in `run_episodes`.
pub use nearmiss_scenarios::EPISODES_PER_GROUP as GROUP_EPISODES;

/// Raw image bytes of a row group of a file with cameras: a row group holds as many rows as
/// carry this many bytes of images (at least one).
pub const ROW_GROUP_IMAGE_BYTES: usize = 64 << 20;
/// Raw image bytes of a batch handed from the simulation to the writer (at least one row).
pub const BATCH_IMAGE_BYTES: usize = 4 << 20;
/// Raw bytes of a data page of an image column, before compression (at least one image).
pub const PAGE_IMAGE_BYTES: usize = 1 << 20;

/// How a scenario's images are laid out in rows, batches, pages and row groups.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ImageLayout {
    /// Bytes of one image of each camera, in the scenario's order.
    pub image_bytes: Vec<usize>,
    /// Bytes of images per row (the sum).
    pub row_bytes: usize,
    /// Rows per batch handed to the writer.
    pub batch_rows: usize,
    /// Rows per row group.
    pub row_group_rows: usize,
    /// Rows per mini-batch of the Parquet encoder, where it checks the page size.
    pub write_batch_rows: usize,
}

impl ImageLayout {
    /// The layout of `scenario`'s images, or `None` without cameras.
    pub fn of(scenario: &Scenario) -> Option<Self> {
        if scenario.cameras.is_empty() {
            return None;
        }
        let image_bytes: Vec<usize> = scenario
            .cameras
            .iter()
            .map(|c| nearmiss_camera::Image::byte_len(c.kind, c.camera.width, c.camera.height))
            .collect();
        let row_bytes: usize = image_bytes.iter().sum();
        let largest = image_bytes.iter().copied().max().unwrap_or(1).max(1);
        let rows = |budget: usize, per: usize| (budget / per.max(1)).max(1);
        Some(Self {
            batch_rows: rows(BATCH_IMAGE_BYTES, row_bytes),
            row_group_rows: rows(ROW_GROUP_IMAGE_BYTES, row_bytes),
            write_batch_rows: rows(PAGE_IMAGE_BYTES, largest).min(1024),
            image_bytes,
            row_bytes,
        })
    }
}

/// What to collect.
#[derive(Clone, Debug, PartialEq)]
pub struct CollectConfig {
    /// Index of the demonstrating mode in the scenario's `modes` (see [`mode_index`]).
    pub mode: usize,
    /// How each episode's setting is chosen.
    pub setting: SettingChoice,
    /// Master seed.
    pub seed: u64,
    /// Number of episodes (ids `0..episodes`).
    pub episodes: u64,
    /// Episodes per chunk and row group; a positive multiple of [`GROUP_EPISODES`]. (Scenarios
    /// with cameras stream in row groups of [`ImageLayout::row_group_rows`] rows instead.)
    pub chunk_episodes: u64,
    /// zstd level of the data pages (1 = fastest; 1..=22).
    pub zstd_level: i32,
}

impl CollectConfig {
    /// `episodes` episodes of mode `mode` with seed `seed`, mixed settings, default chunking
    /// (1024 episodes) and compression (zstd level 1).
    pub fn new(mode: usize, seed: u64, episodes: u64) -> Self {
        Self {
            mode,
            setting: SettingChoice::Mixed,
            seed,
            episodes,
            chunk_episodes: 1024,
            zstd_level: 1,
        }
    }
}

/// A policy that drives while the expert labels ([`collect`] with `Some(driver)`).
pub struct Driver<'a> {
    /// Its name, recorded in the sidecar (e.g. `mode:models/coil:timid`).
    pub name: String,
    /// Makes a fresh copy (one per worker group).
    pub make: &'a (dyn Fn() -> Box<dyn Policy> + Sync),
}

/// What [`collect`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct CollectSummary {
    /// The data file.
    pub data_path: PathBuf,
    /// Its sidecar.
    pub sidecar_path: PathBuf,
    /// Size of the data file, bytes.
    pub bytes: u64,
    /// The sidecar's content (episodes, rows, layout, …).
    pub sidecar: Sidecar,
}

/// The index of the mode called `name`, or an error listing the scenario's modes.
pub fn mode_index(scenario: &Scenario, name: &str) -> Result<usize, DemosError> {
    scenario
        .spec
        .mode_index(name)
        .ok_or_else(|| DemosError::UnknownMode {
            scenario: scenario.name().to_string(),
            mode: name.to_string(),
            valid: scenario.spec.modes.iter().map(|m| m.name.clone()).collect(),
        })
}

/// `mixed`, `difficult` or `easy`.
pub fn setting_name(choice: SettingChoice) -> &'static str {
    match choice {
        SettingChoice::Mixed => "mixed",
        SettingChoice::Difficult => "difficult",
        SettingChoice::Easy => "easy",
    }
}

/// The sidecar of a collection, with `rows` still 0.
fn sidecar_for(scenario: &Scenario, config: &CollectConfig) -> Sidecar {
    let spec = &scenario.spec;
    let components: Vec<String> = scenario.component_names().to_vec();
    let obs_columns: Vec<String> = components
        .iter()
        .map(|c| schema::observation_column(c))
        .collect();
    let b = spec.action;
    let cameras = sidecar::cameras_of(scenario);
    let image_columns: Vec<String> = cameras.iter().map(|c| c.column.clone()).collect();
    Sidecar {
        format: FORMAT.to_string(),
        format_version: if cameras.is_empty() {
            FORMAT_VERSION_WITHOUT_CAMERAS
        } else {
            FORMAT_VERSION
        },
        nearmiss_version: env!("CARGO_PKG_VERSION").to_string(),
        scenario: ScenarioInfo {
            name: scenario.name().to_string(),
            origin: scenario.origin.clone(),
            source_fnv1a64: format!("{:016x}", sidecar::fnv1a64(scenario.source.as_bytes())),
            source: scenario.source.clone(),
            dt: spec.dt.get(),
            horizon: spec.horizon.get(),
        },
        seed: config.seed,
        mode: spec.modes[config.mode].name.clone(),
        mode_index: config.mode as u32,
        modes: spec.modes.iter().map(|m| m.name.clone()).collect(),
        setting: setting_name(config.setting).to_string(),
        episodes: config.episodes,
        rows: 0,
        columns: schema::file_column_names(&obs_columns, &image_columns),
        observation: ObservationInfo {
            components,
            columns: obs_columns,
        },
        row_group_rows: ImageLayout::of(scenario).map(|l| l.row_group_rows as u64),
        cameras,
        action: ActionInfo {
            names: schema::ACTION.iter().map(|s| s.to_string()).collect(),
            low: vec![b.steering.lo, b.acceleration.lo],
            high: vec![b.steering.hi, b.acceleration.hi],
        },
        chunk_episodes: config.chunk_episodes,
        compression: format!("zstd({})", config.zstd_level),
        driver: None,
        person: None,
        data: None,
    }
}

/// Column buffers of a run of consecutive episodes.
#[derive(Default)]
struct Columns {
    episode: Vec<u64>,
    step: Vec<u32>,
    t: Vec<f64>,
    setting: Vec<u8>,
    obs: Vec<Vec<f32>>,
    steer: Vec<f32>,
    accel: Vec<f32>,
    mode_index: Vec<u8>,
    reward: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    collision: Vec<bool>,
    destination: Vec<bool>,
    /// Per camera: the bytes of one image, and the images of the rows, concatenated.
    images: Vec<(usize, Vec<u8>)>,
}

impl Columns {
    fn new(obs_dim: usize, image_bytes: &[usize], capacity: usize) -> Self {
        let c = capacity;
        Self {
            images: image_bytes
                .iter()
                .map(|&n| (n, Vec::with_capacity(n * c)))
                .collect(),
            episode: Vec::with_capacity(c),
            step: Vec::with_capacity(c),
            t: Vec::with_capacity(c),
            setting: Vec::with_capacity(c),
            obs: (0..obs_dim).map(|_| Vec::with_capacity(c)).collect(),
            steer: Vec::with_capacity(c),
            accel: Vec::with_capacity(c),
            mode_index: Vec::with_capacity(c),
            reward: Vec::with_capacity(c),
            terminated: Vec::with_capacity(c),
            truncated: Vec::with_capacity(c),
            collision: Vec::with_capacity(c),
            destination: Vec::with_capacity(c),
        }
    }

    fn rows(&self) -> usize {
        self.episode.len()
    }

    /// Empties the buffers (keeping their allocations).
    fn clear(&mut self) {
        self.episode.clear();
        self.step.clear();
        self.t.clear();
        self.setting.clear();
        self.obs.iter_mut().for_each(Vec::clear);
        self.steer.clear();
        self.accel.clear();
        self.mode_index.clear();
        self.reward.clear();
        self.terminated.clear();
        self.truncated.clear();
        self.collision.clear();
        self.destination.clear();
        self.images.iter_mut().for_each(|(_, v)| v.clear());
    }

    fn into_batch(self, schema: &SchemaRef, settings: &ArrayRef, modes: &ArrayRef) -> RecordBatch {
        let rows = self.episode.len();
        let keys = UInt8Array::from(self.mode_index);
        let mut cols: Vec<ArrayRef> = vec![
            Arc::new(UInt64Array::from(self.episode)),
            Arc::new(UInt32Array::from(self.step)),
            Arc::new(Float64Array::from(self.t)),
            Arc::new(DictionaryArray::<UInt8Type>::new(
                UInt8Array::from(self.setting),
                Arc::clone(settings),
            )),
        ];
        cols.extend(
            self.obs
                .into_iter()
                .map(|c| Arc::new(Float32Array::from(c)) as ArrayRef),
        );
        cols.extend([
            Arc::new(Float32Array::from(self.steer)) as ArrayRef,
            Arc::new(Float32Array::from(self.accel)),
            Arc::new(DictionaryArray::<UInt8Type>::new(
                keys.clone(),
                Arc::clone(modes),
            )),
            Arc::new(keys),
            Arc::new(Float32Array::from(self.reward)),
            Arc::new(BooleanArray::from(self.terminated)),
            Arc::new(BooleanArray::from(self.truncated)),
            Arc::new(BooleanArray::from(self.collision)),
            Arc::new(BooleanArray::from(self.destination)),
        ]);
        cols.extend(self.images.into_iter().map(|(n, data)| {
            // Offsets fit in i32: a batch holds at most BATCH_IMAGE_BYTES of images, or one
            // row, and an image is at most 1024 × 1024 × 4 bytes.
            let offsets = OffsetBuffer::<i32>::from_lengths(std::iter::repeat_n(n, rows));
            Arc::new(BinaryArray::new(offsets, Buffer::from_vec(data), None)) as ArrayRef
        }));
        RecordBatch::try_new(Arc::clone(schema), cols).expect("columns match the schema")
    }
}

/// Runs one episode with [`run_episode`] (so it is exactly the episode `nearmiss run` plays),
/// appending a row per step to `cols` and calling `after_row` after each (which may hand the
/// rows on and empty `cols`); returns the number of steps. With `labeller`, the rows' actions
/// are its actions on the same observations instead of the applied ones.
#[allow(clippy::too_many_arguments)]
fn record_episode<P: Policy + ?Sized>(
    env: &mut Env,
    policy: &mut P,
    mut labeller: Option<&mut Expert>,
    seed: u64,
    episode: u64,
    mode: u8,
    cols: &mut Columns,
    after_row: &mut dyn FnMut(&mut Columns),
) -> Result<u32, DemosError> {
    let mut step = 0u32;
    let scenario_name = env.scenario().episodes_of().to_string();
    let mut label_rng = episode_rng(seed, &scenario_name, episode, Process::Labeller);
    if let Some(l) = labeller.as_deref_mut() {
        l.reset(&mut label_rng);
    }
    let summary = run_episode(env, policy, seed, episode, |rec| {
        let (obs, out) = (rec.observation, rec.outcome);
        cols.episode.push(episode);
        cols.step.push(step);
        cols.t.push(obs.t);
        cols.setting.push(match out.info.setting {
            Setting::Difficult => 0u8,
            Setting::Easy => 1u8,
        });
        for (c, &v) in cols.obs.iter_mut().zip(&obs.values) {
            c.push(v);
        }
        let action = match labeller.as_deref_mut() {
            Some(l) => l.act(obs, &mut label_rng),
            None => out.info.applied,
        };
        cols.steer.push(action.steering as f32);
        cols.accel.push(action.acceleration as f32);
        cols.mode_index.push(mode);
        cols.reward.push(out.reward as f32);
        cols.terminated.push(out.terminated);
        cols.truncated.push(out.truncated);
        cols.collision.push(out.info.collision);
        cols.destination.push(out.info.destination);
        // The images of the same observation as the state columns.
        for ((n, c), image) in cols.images.iter_mut().zip(&obs.images) {
            debug_assert_eq!(image.data.len(), *n);
            c.extend_from_slice(&image.data);
        }
        step += 1;
        after_row(cols);
    })
    .map_err(|source| DemosError::Env { episode, source })?;
    Ok(summary.steps)
}

/// Who drives the recorded episodes, and whose actions the rows hold.
#[derive(Clone, Copy)]
enum Source<'a> {
    /// The mode's expert drives and its actions are recorded.
    Expert,
    /// Another policy drives; the expert labels (DAgger).
    Driven(&'a Driver<'a>),
    /// Recorded actions are played back and recorded (a person's driving).
    Playback(&'a Playback),
}

/// The policies of one group of episodes: the expert, and the driver if there is one.
struct GroupPolicies {
    expert: Expert,
    driving: Option<Box<dyn Policy>>,
}

impl GroupPolicies {
    fn new(scenario: &Scenario, mode: usize, source: Source<'_>) -> Self {
        Self {
            expert: scenario.expert(mode),
            driving: match source {
                Source::Driven(d) => Some((d.make)()),
                _ => None,
            },
        }
    }

    /// Episode `e` under `source`, its rows appended to `cols` (see [`record_episode`]).
    fn record(
        &mut self,
        env: &mut Env,
        source: Source<'_>,
        config: &CollectConfig,
        e: u64,
        cols: &mut Columns,
        after_row: &mut dyn FnMut(&mut Columns),
    ) -> Result<u32, DemosError> {
        let (seed, mode) = (config.seed, config.mode as u8);
        match (source, self.driving.as_deref_mut()) {
            (Source::Playback(p), _) => {
                let actions = p.episodes.get(e as usize).map(Vec::as_slice).unwrap_or(&[]);
                let mut policy = PlaybackPolicy { actions, next: 0 };
                let steps = record_episode(env, &mut policy, None, seed, e, mode, cols, after_row)?;
                if steps as usize != actions.len() {
                    return Err(DemosError::InvalidOptions(format!(
                        "episode {e} played back ended after {steps} steps but {} actions were \
                         recorded: the actions were recorded on another scenario or version",
                        actions.len()
                    )));
                }
                Ok(steps)
            }
            (_, Some(p)) => record_episode(
                env,
                p,
                Some(&mut self.expert),
                seed,
                e,
                mode,
                cols,
                after_row,
            ),
            (_, None) => {
                record_episode(env, &mut self.expert, None, seed, e, mode, cols, after_row)
            }
        }
    }
}

/// Plays recorded actions back, one per step (zero after the last, which a faithful playback
/// never reaches).
struct PlaybackPolicy<'a> {
    actions: &'a [Control],
    next: usize,
}

impl Policy for PlaybackPolicy<'_> {
    fn reset(&mut self, _rng: &mut Rng) {
        self.next = 0;
    }
    fn act(&mut self, _obs: &Observation, _rng: &mut Rng) -> Control {
        let a = self.actions.get(self.next).copied().unwrap_or_default();
        self.next += 1;
        a
    }
}

/// Episodes `first..end` (one group) with a fresh environment and expert (and driver).
fn record_group(
    scenario: &Arc<Scenario>,
    config: &CollectConfig,
    source: Source<'_>,
    first: u64,
    end: u64,
    capacity: usize,
) -> Result<Columns, DemosError> {
    let mut env = Env::new(Arc::clone(scenario), config.setting);
    let mut policies = GroupPolicies::new(scenario, config.mode, source);
    let image_bytes: Vec<usize> = ImageLayout::of(scenario)
        .map(|l| l.image_bytes)
        .unwrap_or_default();
    let mut cols = Columns::new(scenario.layout.len(), &image_bytes, capacity);
    for e in first..end {
        policies.record(&mut env, source, config, e, &mut cols, &mut |_| {})?;
    }
    Ok(cols)
}

/// Episodes `0..config.episodes` of a scenario with cameras, one group after another, handing
/// every `layout.batch_rows` rows to `send` (which says whether the writer took them). Stops
/// early, without error, when the writer has gone (its error is the one to report).
fn stream_episodes(
    scenario: &Arc<Scenario>,
    config: &CollectConfig,
    source: Source<'_>,
    layout: &ImageLayout,
    send: &mut dyn FnMut(Columns) -> bool,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<(), DemosError> {
    let obs_dim = scenario.layout.len();
    let fresh = || Columns::new(obs_dim, &layout.image_bytes, layout.batch_rows);
    let mut cols = fresh();
    let mut writer_gone = false;
    let n = config.episodes;
    for first in (0..n).step_by(GROUP_EPISODES as usize) {
        // A fresh environment and expert (and driver) per group, as `record_group`.
        let mut env = Env::new(Arc::clone(scenario), config.setting);
        let mut policies = GroupPolicies::new(scenario, config.mode, source);
        for e in first..(first + GROUP_EPISODES).min(n) {
            let hand_on = &mut |c: &mut Columns| {
                if writer_gone {
                    c.clear();
                } else if c.rows() >= layout.batch_rows {
                    writer_gone = !send(std::mem::replace(c, fresh()));
                }
            };
            policies.record(&mut env, source, config, e, &mut cols, hand_on)?;
            if writer_gone {
                return Ok(());
            }
            progress(1);
        }
    }
    if cols.rows() > 0 {
        send(cols);
    }
    Ok(())
}

fn writer_properties(
    schema: &SchemaRef,
    zstd_level: i32,
    images: Option<&ImageLayout>,
) -> Result<WriterProperties, DemosError> {
    let level = ZstdLevel::try_new(zstd_level)
        .map_err(|e| DemosError::InvalidOptions(format!("zstd level {zstd_level}: {e}")))?;
    let mut b = WriterProperties::builder()
        .set_compression(Compression::ZSTD(level))
        .set_max_row_group_row_count(None);
    for f in schema.fields() {
        let path = ColumnPath::new(vec![f.name().clone()]);
        b = match f.name().as_str() {
            // Images: raw bytes, compressed by zstd; a dictionary of whole images, or min/max
            // statistics of them, cost time and say nothing.
            _ if f.data_type() == &DataType::Binary => b
                .set_column_dictionary_enabled(path.clone(), false)
                .set_column_statistics_enabled(path.clone(), EnabledStatistics::None)
                .set_column_encoding(path, Encoding::PLAIN),
            // Runs of equal values and unit steps: delta encoding stores them in a few bits.
            "episode" | "step" => b
                .set_column_dictionary_enabled(path.clone(), false)
                .set_column_encoding(path, Encoding::DELTA_BINARY_PACKED),
            // Continuous quantities: a dictionary of ~10⁵ distinct values per row group costs
            // more than the values; byte-stream-split lets zstd find the slowly varying
            // sign/exponent bytes (measured on Halting Car: 11 B/row instead of 21 B/row, and
            // faster). Flags (`*.visible`) and rewards take few values: dictionary.
            n if f.data_type() == &DataType::Float32
                && !n.ends_with(".visible")
                && n != "reward" =>
            {
                b.set_column_dictionary_enabled(path.clone(), false)
                    .set_column_encoding(path, Encoding::BYTE_STREAM_SPLIT)
            }
            _ => b,
        };
    }
    if let Some(l) = images {
        // Row groups of a bounded size; pages of about PAGE_IMAGE_BYTES (the encoder checks
        // the page size every `write_batch_rows` rows, 1024 by default).
        b = b
            .set_max_row_group_row_count(Some(l.row_group_rows))
            .set_write_batch_size(l.write_batch_rows);
    }
    Ok(b.build())
}

/// Collects `config.episodes` episodes of `scenario` under the expert of mode `config.mode`
/// (or under `driver`, labelled by that expert) into `out` (Parquet) and its sidecar
/// ([`sidecar::sidecar_path`]), replacing both atomically. `progress` is called (from any
/// thread) with the number of episodes just finished. Runs on the current rayon pool; with
/// cameras, on the calling thread, with the encoding on a writer thread (see the module docs).
pub fn collect(
    scenario: &Arc<Scenario>,
    config: &CollectConfig,
    driver: Option<&Driver<'_>>,
    out: &Path,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<CollectSummary, DemosError> {
    let source = driver.map_or(Source::Expert, Source::Driven);
    collect_from(scenario, config, source, out, progress)
}

/// Recorded driving to play back ([`collect_playback`]): a person's episodes.
#[derive(Clone, Debug, PartialEq)]
pub struct Playback {
    /// Who drove, recorded in the sidecar's `driver` (e.g. `human`).
    pub driver: String,
    /// An anonymous id of the person, recorded in the sidecar's `person`.
    pub person: Option<String>,
    /// The actions of episodes `0..`, one per step, as the environment applied them.
    pub episodes: Vec<Vec<Control>>,
}

/// Writes the episodes of `playback` — episode k of `config.seed` driven by its recorded
/// actions, labelled with those actions, as demonstrations of mode `config.mode` — exactly as
/// [`collect`] writes an expert's. `config.episodes` must equal the number of recorded
/// episodes. The environment is deterministic, so each replayed episode is the one that was
/// driven; one that ends after another number of steps than was recorded is refused.
pub fn collect_playback(
    scenario: &Arc<Scenario>,
    config: &CollectConfig,
    playback: &Playback,
    out: &Path,
) -> Result<CollectSummary, DemosError> {
    if config.episodes != playback.episodes.len() as u64 {
        return Err(DemosError::InvalidOptions(format!(
            "{} episodes asked for but {} recorded",
            config.episodes,
            playback.episodes.len()
        )));
    }
    collect_from(scenario, config, Source::Playback(playback), out, &|_| {})
}

fn collect_from(
    scenario: &Arc<Scenario>,
    config: &CollectConfig,
    source: Source<'_>,
    out: &Path,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<CollectSummary, DemosError> {
    if config.mode >= scenario.mode_count() {
        return Err(DemosError::InvalidOptions(format!(
            "mode index {} but scenario {} has {} modes",
            config.mode,
            scenario.name(),
            scenario.mode_count()
        )));
    }
    if config.chunk_episodes == 0 || !config.chunk_episodes.is_multiple_of(GROUP_EPISODES) {
        return Err(DemosError::InvalidOptions(format!(
            "chunk_episodes must be a positive multiple of {GROUP_EPISODES}, got {}",
            config.chunk_episodes
        )));
    }
    let sidecar_target = sidecar::sidecar_path(out);
    for p in [out, sidecar_target.as_path()] {
        nearmiss_output::check_writable(p)?;
    }
    let mut sidecar = sidecar_for(scenario, config);
    match source {
        Source::Expert => {}
        Source::Driven(d) => sidecar.driver = Some(d.name.clone()),
        Source::Playback(p) => {
            sidecar.driver = Some(p.driver.clone());
            sidecar.person = p.person.clone();
        }
    }
    let images = ImageLayout::of(scenario);
    let image_columns: Vec<String> = sidecar.cameras.iter().map(|c| c.column.clone()).collect();
    let schema = schema::file_schema(&sidecar.observation.columns, &image_columns);
    let props = writer_properties(&schema, config.zstd_level, images.as_ref())?;
    let settings: ArrayRef = Arc::new(StringArray::from(SETTINGS.to_vec()));
    let modes: ArrayRef = Arc::new(StringArray::from(sidecar.modes.clone()));

    let data_file = AtomicFile::create(out)?;
    let parquet_err = |source| DemosError::WriteParquet {
        path: out.to_path_buf(),
        source,
    };
    let io_err = |source| DemosError::Io {
        path: out.to_path_buf(),
        source,
    };
    let mut writer = ArrowWriter::try_new(
        // Hashed as written: the sidecar records the SHA-256 (see `sidecar`).
        HashingWriter::new(data_file),
        Arc::clone(&schema),
        Some(props),
    )
    .map_err(parquet_err)?;

    // A rough capacity per group from the horizon, capped: avoids most reallocations.
    let spec = &scenario.spec;
    let max_steps = (spec.horizon.get() / spec.dt.get()).round().max(1.0) as usize;
    let capacity = (GROUP_EPISODES as usize * max_steps / 2).min(1 << 16);

    let n = config.episodes;
    let chunks = n.div_ceil(config.chunk_episodes);
    let (simulated, written) = if let Some(layout) = &images {
        // With cameras: batches streamed to the writer (see the module docs).
        let (tx, rx) = sync_channel::<Columns>(1);
        std::thread::scope(|s| {
            let writer_thread = s.spawn(move || -> Result<(ArrowWriter<_>, u64), DemosError> {
                let mut rows = 0u64;
                for cols in rx {
                    rows += cols.rows() as u64;
                    let batch = cols.into_batch(&schema, &settings, &modes);
                    // Closes a row group every `row_group_rows` rows by itself.
                    writer.write(&batch).map_err(parquet_err)?;
                }
                Ok((writer, rows))
            });
            let result = stream_episodes(
                scenario,
                config,
                source,
                layout,
                &mut |cols| tx.send(cols).is_ok(),
                progress,
            );
            drop(tx);
            let written = writer_thread.join().expect("the writer thread panicked");
            (result, written)
        })
    } else {
        let (tx, rx) = sync_channel::<Vec<Columns>>(1);
        std::thread::scope(|s| {
            let writer_thread = s.spawn(move || -> Result<(ArrowWriter<_>, u64), DemosError> {
                let mut rows = 0u64;
                for chunk in rx {
                    for cols in chunk {
                        rows += cols.rows() as u64;
                        let batch = cols.into_batch(&schema, &settings, &modes);
                        writer.write(&batch).map_err(parquet_err)?;
                    }
                    writer.flush().map_err(parquet_err)?;
                }
                Ok((writer, rows))
            });
            let mut result = Ok(());
            for c in 0..chunks {
                let start = c * config.chunk_episodes;
                let end = (start + config.chunk_episodes).min(n);
                let groups: Vec<(u64, u64)> = (start..end)
                    .step_by(GROUP_EPISODES as usize)
                    .map(|g| (g, (g + GROUP_EPISODES).min(end)))
                    .collect();
                let parts: Result<Vec<Columns>, DemosError> = groups
                    .par_iter()
                    .map(|&(a, b)| {
                        let cols = record_group(scenario, config, source, a, b, capacity)?;
                        progress(b - a);
                        Ok(cols)
                    })
                    .collect();
                match parts {
                    Ok(parts) => {
                        if tx.send(parts).is_err() {
                            break; // the writer failed; its error is reported below
                        }
                    }
                    Err(e) => {
                        result = Err(e);
                        break;
                    }
                }
            }
            drop(tx);
            let written = writer_thread.join().expect("the writer thread panicked");
            (result, written)
        })
    };
    simulated?;
    let (mut writer, rows) = written?;

    sidecar.rows = rows;
    let json = serde_json::to_string(&sidecar).expect("a sidecar serialises");
    writer.append_key_value_metadata(KeyValue::new(METADATA_KEY.to_string(), json));
    // Writes the last row group and the footer.
    let (mut data_file, checksum) = writer.into_inner().map_err(parquet_err)?.finish();
    data_file.flush().map_err(io_err)?;
    // Only in the sidecar file: the embedded copy (above) cannot hold its own file's hash.
    sidecar.data = Some(checksum);
    let bytes = std::fs::metadata(data_file.temp_path())
        .map_err(io_err)?
        .len();

    let sidecar_path = sidecar_target;
    let mut pretty = serde_json::to_vec_pretty(&sidecar).expect("a sidecar serialises");
    pretty.push(b'\n');
    // The sidecar last: a kill between the two leaves new data beside the old sidecar, which
    // the reader refuses as a mismatch.
    data_file.commit()?;
    nearmiss_output::write(&sidecar_path, &pretty)?;
    Ok(CollectSummary {
        data_path: out.to_path_buf(),
        sidecar_path,
        bytes,
        sidecar,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nearmiss_scenarios::BUILTIN;

    fn scenario(name: &str) -> Arc<Scenario> {
        Arc::new(Scenario::builtin(name).unwrap().unwrap())
    }

    /// The recorded episodes are the ones `run_episode` runs: same length, same ending, and
    /// each row's observation is the one the expert acted on.
    #[test]
    fn recorded_episodes_match_run_episode() {
        for (name, _) in BUILTIN {
            let s = scenario(name);
            for mode in 0..s.mode_count() {
                let config = CollectConfig {
                    setting: SettingChoice::Mixed,
                    ..CollectConfig::new(mode, 11, 40)
                };
                let cols = record_group(&s, &config, Source::Expert, 0, 40, 0).unwrap();
                let mut env = Env::new(Arc::clone(&s), config.setting);
                let mut policy = s.expert(mode);
                let mut row = 0usize;
                for e in 0..40 {
                    let mut actions = Vec::new();
                    let summary = run_episode(&mut env, &mut policy, 11, e, |rec| {
                        actions.push(rec.outcome.info.applied)
                    })
                    .unwrap();
                    let rows: Vec<usize> = (row..row + summary.steps as usize).collect();
                    assert!(
                        rows.iter().all(|&r| cols.episode[r] == e),
                        "{name}: episode {e} rows"
                    );
                    let last = *rows.last().unwrap();
                    assert_eq!(cols.step[last] + 1, summary.steps, "{name} episode {e}");
                    assert_eq!(cols.collision[last], summary.collision);
                    assert_eq!(cols.destination[last], summary.destination);
                    assert_eq!(cols.truncated[last], summary.truncated);
                    assert!(rows[..rows.len() - 1]
                        .iter()
                        .all(|&r| !cols.terminated[r] && !cols.truncated[r]));
                    let reward: f64 = rows.iter().map(|&r| cols.reward[r] as f64).sum();
                    assert!((reward - summary.reward).abs() < 1e-3 * (1.0 + summary.reward.abs()));
                    for (k, a) in actions.iter().enumerate() {
                        assert_eq!(cols.accel[row + k], a.acceleration as f32);
                    }
                    row += summary.steps as usize;
                }
                assert_eq!(row, cols.rows());
            }
        }
    }

    /// A playback of the actions an expert applied writes the expert's own rows: the same
    /// episodes, observations, actions and flags, whatever drove them.
    #[test]
    fn a_playback_of_recorded_actions_writes_the_episodes_that_were_driven() {
        for name in ["merge", "halting-car"] {
            let s = scenario(name);
            let config = CollectConfig::new(1, 5, 6);
            let mut env = Env::new(Arc::clone(&s), config.setting);
            let mut expert = s.expert(1);
            let episodes: Vec<Vec<Control>> = (0..6)
                .map(|e| {
                    let mut actions = Vec::new();
                    run_episode(&mut env, &mut expert, 5, e, |rec| {
                        actions.push(rec.outcome.info.applied)
                    })
                    .unwrap();
                    actions
                })
                .collect();
            let playback = Playback {
                driver: "human".into(),
                person: Some("p1".into()),
                episodes: episodes.clone(),
            };
            let played = record_group(&s, &config, Source::Playback(&playback), 0, 6, 0).unwrap();
            let expert_rows = record_group(&s, &config, Source::Expert, 0, 6, 0).unwrap();
            assert_eq!(played.episode, expert_rows.episode, "{name}");
            assert_eq!(played.obs, expert_rows.obs, "{name}");
            assert_eq!(played.steer, expert_rows.steer, "{name}");
            assert_eq!(played.accel, expert_rows.accel, "{name}");
            assert_eq!(played.collision, expert_rows.collision, "{name}");
            // One action too few: the episode does not end where the recording says.
            let mut short = playback.clone();
            short.episodes[2].pop();
            let err = record_group(&s, &config, Source::Playback(&short), 0, 6, 0)
                .err()
                .expect("a truncated recording is refused");
            assert!(err.to_string().contains("episode 2"), "{err}");
        }
    }

    /// With a driver, the rows are the driver's states labelled by the expert: a driver that
    /// never steers keeps the merge ego in its lane, while the labels ask to change lanes.
    #[test]
    fn a_driver_drives_and_the_expert_labels() {
        struct Straight;
        impl Policy for Straight {
            fn reset(&mut self, _: &mut nearmiss_scenarios::rng::Rng) {}
            fn act(
                &mut self,
                _: &nearmiss_scenarios::Observation,
                _: &mut nearmiss_scenarios::rng::Rng,
            ) -> nearmiss_sim::Control {
                nearmiss_sim::Control::new(0.0, 0.0)
            }
        }
        let s = scenario("merge");
        let config = CollectConfig::new(0, 3, 8);
        let make = || Box::new(Straight) as Box<dyn Policy>;
        let driver = Driver {
            name: "straight".into(),
            make: &make,
        };
        let cols = record_group(&s, &config, Source::Driven(&driver), 0, 8, 0).unwrap();
        let x = s
            .component_names()
            .iter()
            .position(|c| c == "ego.x")
            .unwrap();
        assert!(
            cols.obs[x].iter().all(|&v| v == 24.0),
            "the driver never steers"
        );
        assert!(
            cols.steer.iter().any(|&u| u > 0.1),
            "the expert's labels steer into the through lane"
        );
        let plain = record_group(&s, &config, Source::Expert, 0, 8, 0).unwrap();
        assert!(
            plain.obs[x].iter().any(|&v| v < 23.0),
            "the expert itself merges"
        );
    }

    #[test]
    fn first_row_holds_the_reset_observation() {
        let s = scenario("halting-car");
        let config = CollectConfig::new(0, 5, 1);
        let cols = record_group(&s, &config, Source::Expert, 3, 4, 0).unwrap();
        let mut env = Env::new(Arc::clone(&s), config.setting);
        let obs = env
            .reset(nearmiss_scenarios::rng::EpisodeKey::new(5, s.name(), 3))
            .values
            .clone();
        let first: Vec<f32> = cols.obs.iter().map(|c| c[0]).collect();
        assert_eq!(first, obs);
        assert_eq!(cols.t[0], 0.0);
        assert!((cols.t[1] - s.spec.dt.get()).abs() < 1e-12);
    }

    #[test]
    fn unknown_modes_list_the_valid_ones() {
        let s = scenario("halting-car");
        assert_eq!(mode_index(&s, "timid").unwrap(), 1);
        let e = mode_index(&s, "reckless").unwrap_err().to_string();
        assert!(
            e.contains("reckless") && e.contains("aggressive, timid"),
            "{e}"
        );
    }

    #[test]
    fn bad_options_are_refused_before_writing() {
        let s = scenario("halting-car");
        let out = std::env::temp_dir().join(format!(
            "nearmiss-demos-badopts-{}.parquet",
            std::process::id()
        ));
        let bad = [
            CollectConfig {
                chunk_episodes: 100,
                ..CollectConfig::new(0, 0, 10)
            },
            CollectConfig {
                chunk_episodes: 0,
                ..CollectConfig::new(0, 0, 10)
            },
            CollectConfig {
                zstd_level: 99,
                ..CollectConfig::new(0, 0, 10)
            },
            CollectConfig::new(7, 0, 10),
        ];
        for c in bad {
            let e = collect(&s, &c, None, &out, &|_| {}).unwrap_err();
            assert!(matches!(e, DemosError::InvalidOptions(_)), "{e}");
            assert!(!out.exists());
        }
    }
}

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
//!
//! Format version 3 is version 2 plus cameras: a scenario observed through cameras gets one
//! binary column of images per camera ([`crate::schema::image_column`]), and the sidecar
//! lists each camera ([`CameraInfo`]: name, column, kind, dtype, shape and the camera's full
//! spec) and the rows per row group ([`Sidecar::row_group_rows`]). Files without cameras are
//! still written, and read, as version 2, byte for byte as before: a version 2 sidecar never
//! names cameras, a version 3 sidecar always does.

use crate::schema;
use nearmiss_camera::ImageKind;
use nearmiss_scenarios::camera_spec::DetectorPreset;
use nearmiss_scenarios::Scenario;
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
    /// The cameras, in the scenario's order, each with its image column (format version 3;
    /// absent, and empty, in version 2).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub cameras: Vec<CameraInfo>,
    /// The action.
    pub action: ActionInfo,
    /// Every column of the file, in order.
    pub columns: Vec<String>,
    /// Episodes per row group (the last one may hold fewer) of a file without cameras. With
    /// cameras the collection's setting is recorded but row groups are `row_group_rows` rows.
    pub chunk_episodes: u64,
    /// Rows per row group (the last one may hold fewer) of a file with cameras (format version
    /// 3): as many rows as hold [`crate::collect::ROW_GROUP_IMAGE_BYTES`] of images, at least
    /// one. Absent in version 2.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub row_group_rows: Option<u64>,
    /// Compression codec of the data pages.
    pub compression: String,
    /// The policy that drove, when it was not the demonstrating mode's expert (`nearmiss collect
    /// --driver`): the rows then hold the states that policy visited, labelled with the
    /// expert's actions (DAgger). Absent for plain expert demonstrations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub driver: Option<String>,
    /// An anonymous id of the person who drove (`driver` `human`, recorded by `nearmiss
    /// serve`'s drive page). Absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub person: Option<String>,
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

/// One camera of the observation: what its column holds and how to rebuild the arrays
/// (`np.frombuffer(cell, dtype).reshape(shape)`, `float32` little-endian), and the camera's
/// whole spec, so that data from another camera is told apart.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraInfo {
    /// The camera's name (the observation key, e.g. `front`).
    pub name: String,
    /// The column holding its images: the name, or `image.NAME` when the name is one of the
    /// fixed columns ([`crate::schema::image_column`]).
    pub column: String,
    /// `rgb`, `detection` or `depth`.
    pub kind: String,
    /// numpy's element type: `uint8` (rgb, detection) or `float32` (depth, little-endian).
    pub dtype: String,
    /// [height, width, channels] of every image; a cell holds H × W × C elements, row-major.
    pub shape: [u64; 3],
    /// Horizontal field of view, degrees.
    pub fov_deg: f64,
    /// [width, height], pixels.
    pub size: [u32; 2],
    /// Where it sits on the ego.
    pub mount: MountInfo,
    /// The detector's error model (detection cameras only), every number resolved.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detector: Option<DetectorInfo>,
}

/// A camera's place on the ego, in the ego's frame (as in the scenario file).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MountInfo {
    /// Metres ahead of the ego's centre.
    pub forward: f64,
    /// Metres to the ego's left.
    pub left: f64,
    /// Lens height, metres.
    pub height: f64,
    /// Degrees counter-clockwise from the ego's heading.
    pub yaw_deg: f64,
}

/// A detection camera's simulated detector: the preset named and the numbers in effect (the
/// preset's, with the scenario's overrides).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorInfo {
    /// `faster-rcnn` or `perfect`.
    pub preset: String,
    /// Fewest visible pixels for a box.
    pub min_pixels: u32,
    /// Recall of small boxes.
    pub recall_small: f64,
    /// Recall of medium boxes.
    pub recall_medium: f64,
    /// Recall of large boxes.
    pub recall_large: f64,
    /// [width, height] box areas are rescaled to before recall is looked up.
    pub reference: [u32; 2],
    /// Edge jitter, fraction of the box side (standard deviation).
    pub jitter: f64,
    /// Mean false boxes per frame.
    pub false_positives: f64,
}

impl CameraInfo {
    /// The kind, if the sidecar names a known one.
    pub fn image_kind(&self) -> Option<ImageKind> {
        ImageKind::parse(&self.kind)
    }

    /// Bytes of one image (H × W × C × element size), if the kind is known and the product fits.
    pub fn image_bytes(&self) -> Option<usize> {
        let kind = self.image_kind()?;
        self.shape
            .iter()
            .try_fold(kind.element_bytes() as u64, |acc, &d| acc.checked_mul(d))
            .and_then(|b| usize::try_from(b).ok())
    }
}

/// The cameras of `scenario` as a sidecar records them (empty without cameras).
pub fn cameras_of(scenario: &Scenario) -> Vec<CameraInfo> {
    let observation_columns: Vec<String> = scenario
        .component_names()
        .iter()
        .map(|c| schema::observation_column(c))
        .collect();
    scenario
        .cameras
        .iter()
        .zip(&scenario.spec.observation.cameras)
        .map(|(setup, spec)| {
            let [h, w, c] = setup.shape();
            let m = spec.mount;
            CameraInfo {
                name: setup.name.clone(),
                column: schema::image_column(&setup.name, &observation_columns),
                kind: setup.kind.as_str().to_string(),
                dtype: setup.kind.dtype().to_string(),
                shape: [h as u64, w as u64, c as u64],
                fov_deg: spec.fov_deg,
                size: [setup.camera.width, setup.camera.height],
                mount: MountInfo {
                    forward: m.forward,
                    left: m.left,
                    height: m.height,
                    yaw_deg: m.yaw_deg,
                },
                detector: setup.detector.map(|d| DetectorInfo {
                    preset: match spec.detector.and_then(|s| s.preset).unwrap_or_default() {
                        DetectorPreset::FasterRcnn => "faster-rcnn",
                        DetectorPreset::Perfect => "perfect",
                    }
                    .to_string(),
                    min_pixels: d.min_pixels,
                    recall_small: d.recall_small,
                    recall_medium: d.recall_medium,
                    recall_large: d.recall_large,
                    reference: [d.reference.0, d.reference.1],
                    jitter: d.jitter,
                    false_positives: d.false_positives,
                }),
            }
        })
        .collect()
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

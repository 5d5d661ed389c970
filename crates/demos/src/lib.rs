//! # nearmiss-demos
//!
//! Expert demonstrations for conditional imitation: [`collect`] runs a scenario's expert of
//! one mode for N episodes on all cores and streams one row per low-level step to a Parquet
//! file (columns in [`schema`]), with a JSON [`sidecar`] next to it; [`read_demos`] loads a
//! file back for the learner after checking it against its sidecar.
//!
//! pandas and polars read the files natively (`pd.read_parquet`, `pl.read_parquet`); the
//! sidecar (`FILE.parquet.json`) says which scenario, seed, mode and observation layout the
//! rows come from, and the size and SHA-256 of the data file, which the reader verifies: a
//! corrupt file, or a data file beside another file's sidecar, is refused before it is parsed.
//! The reader also checks the values: actions within the sidecar's bounds, observations
//! finite, naming the file, column and row of the first bad value.
//!
//! A scenario with cameras adds one binary column of raw image bytes per camera (format
//! version 3, see [`schema`] and [`sidecar::CameraInfo`]); [`read_demos`] checks every image's
//! length against its camera's shape and [`read_images`] returns one camera's images.

pub mod collect;
mod error;
pub mod read;
pub mod schema;
pub mod sidecar;

pub use collect::{
    collect, collect_playback, mode_index, CollectConfig, CollectSummary, Driver, ImageLayout,
    Playback,
};
pub use error::DemosError;
pub use read::{read_demos, read_images, read_sidecar, CameraImages, Demos};
pub use sidecar::{
    cameras_of, fnv1a64, sha256_hex, sidecar_path, CameraInfo, DataChecksum, Sidecar,
};

/// The sidecar's `format`.
pub const FORMAT: &str = "nearmiss-demos";
/// The sidecar's newest `format_version`: bumped whenever the columns or the sidecar change.
/// Version 2 added [`sidecar::DataChecksum`] (size and SHA-256 of the data file); version 3
/// added cameras (one image column per camera, [`sidecar::CameraInfo`] in the sidecar). It is
/// written only for scenarios with cameras: files without are still version 2
/// ([`FORMAT_VERSION_WITHOUT_CAMERAS`]), byte for byte as before.
pub const FORMAT_VERSION: u32 = 3;
/// The `format_version` of a file without cameras.
pub const FORMAT_VERSION_WITHOUT_CAMERAS: u32 = 2;

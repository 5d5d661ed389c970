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

pub mod collect;
mod error;
pub mod read;
pub mod schema;
pub mod sidecar;

pub use collect::{collect, mode_index, CollectConfig, CollectSummary, Driver};
pub use error::DemosError;
pub use read::{read_demos, read_sidecar, Demos};
pub use sidecar::{fnv1a64, sha256_hex, sidecar_path, DataChecksum, Sidecar};

/// The sidecar's `format`.
pub const FORMAT: &str = "nearmiss-demos";
/// The sidecar's `format_version`: bumped whenever the columns or the sidecar change.
/// Version 2 added [`sidecar::DataChecksum`] (size and SHA-256 of the data file).
pub const FORMAT_VERSION: u32 = 2;

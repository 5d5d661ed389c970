//! Weights as safetensors bytes, training checkpoints, and atomic file writes.

use crate::error::LearnError;
use crate::imitation::{EpochLog, TrainConfig};
use crate::network::{BranchedMlp, NetworkShape};
use burn::store::{ModuleSnapshot, SafetensorsStore};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::Path;

/// The training state after an epoch.
#[derive(Clone, Debug, Default)]
pub struct Checkpoint {
    /// Epochs done.
    pub epoch: usize,
    /// Best validation loss so far.
    pub best_loss: Option<f64>,
    /// Epoch of the best validation loss.
    pub best_epoch: usize,
    /// Epochs since the best.
    pub since_best: usize,
    /// Every epoch so far.
    pub log: Vec<EpochLog>,
    /// The latest weights (safetensors bytes).
    pub weights: Vec<u8>,
    /// The best weights.
    pub best_weights: Option<Vec<u8>>,
}

#[derive(Serialize, Deserialize)]
struct CheckpointMeta {
    format: String,
    epoch: usize,
    best_loss: Option<f64>,
    best_epoch: usize,
    since_best: usize,
    log: Vec<EpochLog>,
    shape: NetworkShape,
    config: TrainConfig,
}

const FORMAT: &str = "nearmiss-checkpoint-1";

/// The network's weights as safetensors bytes.
pub fn weights_bytes(net: &BranchedMlp) -> Result<Vec<u8>, LearnError> {
    let mut store = SafetensorsStore::from_bytes(None);
    net.save_into(&mut store)
        .map_err(|e| mismatch("<memory>", e))?;
    store.get_bytes().map_err(|e| mismatch("<memory>", e))
}

/// Loads safetensors bytes into `net` (of the right shape), refusing missing or misshapen
/// tensors.
pub fn weights_into(mut net: BranchedMlp, bytes: &[u8]) -> Result<BranchedMlp, LearnError> {
    let mut store = SafetensorsStore::from_bytes(Some(bytes.to_vec()));
    let applied = net
        .load_from(&mut store)
        .map_err(|e| mismatch("weights", e))?;
    if !applied.is_success() {
        return Err(LearnError::Mismatch {
            path: "weights".into(),
            message: format!("the weights do not fit the network: {applied}"),
        });
    }
    Ok(net)
}

fn mismatch(path: &str, e: impl std::fmt::Display) -> LearnError {
    LearnError::Mismatch {
        path: path.to_string(),
        message: e.to_string(),
    }
}

/// Writes `bytes` to `path` through a temporary file in the same directory and a rename.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    let io = |source| LearnError::Io {
        path: path.display().to_string(),
        source,
    };
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io)
}

fn read(path: &Path) -> Result<Vec<u8>, LearnError> {
    std::fs::read(path).map_err(|source| LearnError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// Saves the state after an epoch to `dir` (`checkpoint.json`, `checkpoint.safetensors`,
/// `checkpoint-best.safetensors`); the metadata is written last, so a checkpoint is only ever
/// seen whole.
pub fn save(
    dir: &Path,
    c: &Checkpoint,
    shape: &NetworkShape,
    config: &TrainConfig,
) -> Result<(), LearnError> {
    std::fs::create_dir_all(dir).map_err(|source| LearnError::Io {
        path: dir.display().to_string(),
        source,
    })?;
    write_atomically(&dir.join("checkpoint.safetensors"), &c.weights)?;
    if let Some(best) = &c.best_weights {
        write_atomically(&dir.join("checkpoint-best.safetensors"), best)?;
    }
    let meta = CheckpointMeta {
        format: FORMAT.into(),
        epoch: c.epoch,
        best_loss: c.best_loss,
        best_epoch: c.best_epoch,
        since_best: c.since_best,
        log: c.log.clone(),
        shape: shape.clone(),
        config: config.clone(),
    };
    let json = serde_json::to_vec_pretty(&meta).expect("serialisable");
    write_atomically(&dir.join("checkpoint.json"), &json)
}

/// Loads the checkpoint in `dir`, refusing one made for another network or configuration
/// (`max_epochs` may differ: a run can be extended).
pub fn load(
    dir: &Path,
    shape: &NetworkShape,
    config: &TrainConfig,
) -> Result<Checkpoint, LearnError> {
    let meta_path = dir.join("checkpoint.json");
    let meta: CheckpointMeta = serde_json::from_slice(&read(&meta_path)?).map_err(|e| {
        mismatch(
            &meta_path.display().to_string(),
            format!("not a checkpoint: {e}"),
        )
    })?;
    let p = meta_path.display().to_string();
    if meta.format != FORMAT {
        return Err(mismatch(
            &p,
            format!("unknown checkpoint format {:?}", meta.format),
        ));
    }
    if &meta.shape != shape {
        return Err(mismatch(
            &p,
            format!(
                "made for network {:?}, this run builds {:?}",
                meta.shape, shape
            ),
        ));
    }
    let same_run = TrainConfig {
        max_epochs: config.max_epochs,
        ..meta.config.clone()
    };
    if &same_run != config {
        return Err(mismatch(&p, "made with other training settings; resume with the same flags (only --epochs may change)"));
    }
    let best = dir.join("checkpoint-best.safetensors");
    Ok(Checkpoint {
        epoch: meta.epoch,
        best_loss: meta.best_loss,
        best_epoch: meta.best_epoch,
        since_best: meta.since_best,
        log: meta.log,
        weights: read(&dir.join("checkpoint.safetensors"))?,
        best_weights: if best.exists() {
            Some(read(&best)?)
        } else {
            None
        },
    })
}

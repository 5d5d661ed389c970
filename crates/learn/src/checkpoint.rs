//! Weights as safetensors bytes, and training checkpoints.

use crate::error::LearnError;
use crate::imitation::{EpochLog, TrainConfig};
use burn::store::{ModuleSnapshot, SafetensorsStore};
use serde::{Deserialize, Serialize};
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

impl Checkpoint {
    /// Records a finished epoch: its weights become the latest, and also the best when its
    /// validation loss is below the best so far by more than the fraction `min_improvement`.
    /// Returns whether they became the best.
    pub fn record_epoch(
        &mut self,
        epoch: usize,
        validation_loss: f64,
        weights: Vec<u8>,
        min_improvement: f64,
    ) -> bool {
        let improved = self
            .best_loss
            .is_none_or(|b| validation_loss < b * (1.0 - min_improvement));
        if improved {
            self.best_loss = Some(validation_loss);
            self.best_epoch = epoch;
            self.since_best = 0;
            self.best_weights = Some(weights.clone());
        } else {
            self.since_best += 1;
        }
        self.epoch = epoch;
        self.weights = weights;
        improved
    }
}

/// A run's provenance: what it trains on, as named fingerprints (e.g. `training data` → `12000 samples, sha256
/// …`, `data[0]` → a file and its hash). A checkpoint records them and a resume must present the
/// same, so that a run never continues on other data or another model.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Provenance(pub Vec<(String, String)>);

impl Provenance {
    /// Adds a named fingerprint.
    pub fn push(&mut self, name: impl Into<String>, value: impl Into<String>) {
        self.0.push((name.into(), value.into()));
    }

    /// Refuses `self` (this run's) where it differs from `recorded` (the checkpoint's), naming
    /// each difference.
    pub fn check_resume(&self, recorded: &Provenance, checkpoint: &Path) -> Result<(), LearnError> {
        if self == recorded {
            return Ok(());
        }
        let mut diffs = Vec::new();
        for (name, was) in &recorded.0 {
            match self.0.iter().find(|(n, _)| n == name) {
                Some((_, now)) if now != was => diffs.push(format!("{name}: was {was}, now {now}")),
                None => diffs.push(format!("{name}: was {was}, now absent")),
                _ => {}
            }
        }
        for (name, now) in &self.0 {
            if !recorded.0.iter().any(|(n, _)| n == name) {
                diffs.push(format!("{name}: absent before, now {now}"));
            }
        }
        if diffs.is_empty() {
            diffs.push("the same inputs in another order".into());
        }
        Err(LearnError::ResumeMismatch {
            path: checkpoint.display().to_string(),
            differences: diffs,
        })
    }
}

/// A file the metadata names, with its hash: metadata written last names the weights it goes
/// with, so a checkpoint is consistent whatever moment a kill interrupts it.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Named {
    file: String,
    sha256: String,
}

#[derive(Serialize, Deserialize)]
struct CheckpointMeta {
    format: String,
    epoch: usize,
    best_loss: Option<f64>,
    best_epoch: usize,
    since_best: usize,
    log: Vec<EpochLog>,
    /// The network's shape (a state or a camera network's), as JSON.
    shape: serde_json::Value,
    config: TrainConfig,
    provenance: Provenance,
    weights: Named,
    best_weights: Option<Named>,
}

const FORMAT: &str = "nearmiss-checkpoint-2";
const META_FILE: &str = "checkpoint.json";

/// The network's weights as safetensors bytes.
pub fn weights_bytes<M: ModuleSnapshot>(net: &M) -> Result<Vec<u8>, LearnError> {
    let mut store = SafetensorsStore::from_bytes(None);
    net.save_into(&mut store)
        .map_err(|e| mismatch("<memory>", e))?;
    let bytes = store.get_bytes().map_err(|e| mismatch("<memory>", e))?;
    canonical_safetensors(&bytes)
}

/// The same safetensors file with its JSON header's keys sorted (burn writes its metadata map in
/// hash order), so that equal weights give equal bytes and equal hashes. Tensor offsets are
/// relative to the data section, which is unchanged.
pub fn canonical_safetensors(bytes: &[u8]) -> Result<Vec<u8>, LearnError> {
    let bad = |m: &str| mismatch("<safetensors>", m);
    let n = bytes
        .get(..8)
        .map(|h| u64::from_le_bytes(h.try_into().expect("8 bytes")))
        .ok_or_else(|| bad("shorter than its header length"))?;
    let end = usize::try_from(n)
        .ok()
        .and_then(|n| n.checked_add(8))
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| bad("header length past the end"))?;
    let header: serde_json::Value =
        serde_json::from_slice(&bytes[8..end]).map_err(|e| bad(&e.to_string()))?;
    let mut json = String::new();
    write_sorted(&header, &mut json);
    // Padded with spaces to a multiple of 8, as safetensors aligns its data.
    while !json.len().is_multiple_of(8) {
        json.push(' ');
    }
    let mut out = Vec::with_capacity(8 + json.len() + bytes.len() - end);
    out.extend_from_slice(&(json.len() as u64).to_le_bytes());
    out.extend_from_slice(json.as_bytes());
    out.extend_from_slice(&bytes[end..]);
    Ok(out)
}

/// Compact JSON with every object's keys in sorted order (whatever order `Map` keeps).
fn write_sorted(v: &serde_json::Value, out: &mut String) {
    match v {
        serde_json::Value::Object(map) => {
            let mut keys: Vec<&String> = map.keys().collect();
            keys.sort();
            out.push('{');
            for (i, k) in keys.into_iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push_str(&serde_json::Value::String(k.clone()).to_string());
                out.push(':');
                write_sorted(&map[k], out);
            }
            out.push('}');
        }
        serde_json::Value::Array(items) => {
            out.push('[');
            for (i, item) in items.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                write_sorted(item, out);
            }
            out.push(']');
        }
        leaf => out.push_str(&leaf.to_string()),
    }
}

/// Loads safetensors bytes into `net` (of the right shape), refusing missing or misshapen
/// tensors.
pub fn weights_into<M: ModuleSnapshot>(mut net: M, bytes: &[u8]) -> Result<M, LearnError> {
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

fn read(path: &Path) -> Result<Vec<u8>, LearnError> {
    std::fs::read(path).map_err(|source| LearnError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// Saves the state after an epoch to `dir`: the weights as `weights-EPOCH.safetensors` (and
/// the best as `best-EPOCH.safetensors`), then `checkpoint.json` naming them with their hashes,
/// then removes the files it no longer names. Files a checkpoint names are never overwritten, so
/// a kill at any moment leaves either the previous checkpoint or this one, whole.
pub fn save(
    dir: &Path,
    c: &Checkpoint,
    shape: &impl Serialize,
    config: &TrainConfig,
    provenance: &Provenance,
) -> Result<(), LearnError> {
    std::fs::create_dir_all(dir).map_err(|source| LearnError::Io {
        path: dir.display().to_string(),
        source,
    })?;
    let put = |file: String, bytes: &[u8]| -> Result<Named, LearnError> {
        let sha256 = nearmiss_output::sha256(bytes);
        let path = dir.join(&file);
        // The same epoch saved again (a resume that trains nothing new) has the same name;
        // replace it only if its content differs, which an interrupted save cannot cause.
        let same = std::fs::read(&path).is_ok_and(|old| nearmiss_output::sha256(&old) == sha256);
        if !same {
            nearmiss_output::write(&path, bytes)?;
        }
        Ok(Named { file, sha256 })
    };
    let weights = put(format!("weights-{}.safetensors", c.epoch), &c.weights)?;
    let best_weights = match &c.best_weights {
        Some(best) => Some(put(format!("best-{}.safetensors", c.best_epoch), best)?),
        None => None,
    };
    let meta = CheckpointMeta {
        format: FORMAT.into(),
        epoch: c.epoch,
        best_loss: c.best_loss,
        best_epoch: c.best_epoch,
        since_best: c.since_best,
        log: c.log.clone(),
        shape: serde_json::to_value(shape).expect("serialisable"),
        config: config.clone(),
        provenance: provenance.clone(),
        weights,
        best_weights,
    };
    let json = serde_json::to_vec_pretty(&meta).expect("serialisable");
    nearmiss_output::write(&dir.join(META_FILE), &json)?;
    // Only now are the previous epoch's files unreferenced.
    let keep: Vec<&str> = std::iter::once(meta.weights.file.as_str())
        .chain(meta.best_weights.as_ref().map(|b| b.file.as_str()))
        .collect();
    if let Ok(entries) = std::fs::read_dir(dir) {
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            let ours = (name.starts_with("weights-") || name.starts_with("best-"))
                && name.ends_with(".safetensors");
            if ours && !keep.contains(&name.as_str()) {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
    Ok(())
}

/// Loads the checkpoint in `dir`, refusing one made for another network, configuration or
/// inputs (`max_epochs` may differ: a run can be extended), and one whose weights do not match
/// the hashes its metadata names.
pub fn load(
    dir: &Path,
    shape: &impl Serialize,
    config: &TrainConfig,
    provenance: &Provenance,
) -> Result<Checkpoint, LearnError> {
    nearmiss_output::clean_stale(dir);
    let meta_path = dir.join(META_FILE);
    let p = meta_path.display().to_string();
    let bytes = read(&meta_path)?;
    let format = serde_json::from_slice::<serde_json::Value>(&bytes)
        .ok()
        .and_then(|v| v.get("format").and_then(|f| f.as_str()).map(str::to_owned));
    if format.as_deref() != Some(FORMAT) {
        return Err(mismatch(
            &p,
            format!(
                "checkpoint format {format:?}, this version reads {FORMAT:?} (start the run again without --resume)"
            ),
        ));
    }
    let meta: CheckpointMeta = serde_json::from_slice(&bytes)
        .map_err(|e| mismatch(&p, format!("not a checkpoint: {e}")))?;
    let shape = serde_json::to_value(shape).expect("serialisable");
    if meta.shape != shape {
        return Err(mismatch(
            &p,
            format!("made for network {}, this run builds {shape}", meta.shape),
        ));
    }
    let same_run = TrainConfig {
        max_epochs: config.max_epochs,
        ..meta.config.clone()
    };
    if &same_run != config {
        return Err(mismatch(&p, "made with other training settings; resume with the same flags (only --epochs may change)"));
    }
    provenance.check_resume(&meta.provenance, &meta_path)?;
    let named = |n: &Named| -> Result<Vec<u8>, LearnError> {
        let path = dir.join(&n.file);
        if n.file.contains(['/', '\\']) {
            return Err(mismatch(
                &p,
                format!("names a file outside the directory: {:?}", n.file),
            ));
        }
        let bytes = read(&path)?;
        if nearmiss_output::sha256(&bytes) != n.sha256 {
            return Err(mismatch(
                &path.display().to_string(),
                "does not match the hash its checkpoint.json names (corrupt, or replaced); start the run again without --resume",
            ));
        }
        Ok(bytes)
    };
    Ok(Checkpoint {
        epoch: meta.epoch,
        best_loss: meta.best_loss,
        best_epoch: meta.best_epoch,
        since_best: meta.since_best,
        log: meta.log,
        weights: named(&meta.weights)?,
        best_weights: meta.best_weights.as_ref().map(named).transpose()?,
    })
}

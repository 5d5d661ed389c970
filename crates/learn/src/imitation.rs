//! Imitation learning of a [`BranchedMlp`]: Eq. (1)'s loss, minibatch Adam, a validation split
//! by group (episode), per-branch validation L1 every epoch, early stopping, checkpoints and
//! resume.
//!
//! The trainer sees only tensors: inputs, target outputs, a branch index and a group id per
//! sample. What they mean (observations, actions, modes, episodes) is the caller's business.

use crate::adam::Adam;
use crate::branched_gradient::{sort_batch, FlatBranchedMlp, SortedBatch, Workspace};
use crate::checkpoint::{self, Checkpoint};
use crate::error::LearnError;
use crate::inference::{BatchScratch, InferenceMlp};
use crate::network::{BranchedMlp, NetworkShape};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// Training samples, row-major.
#[derive(Clone, Debug, Default)]
pub struct Dataset {
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// `len × inputs` inputs (raw; the trainer normalises them).
    pub x: Vec<f32>,
    /// `len × outputs` targets.
    pub y: Vec<f32>,
    /// Branch of each sample.
    pub branch: Vec<u8>,
    /// Group of each sample (samples of a group go to the same side of the split).
    pub group: Vec<u64>,
    /// Whether each sample is a keyframe, drawn `TrainConfig::keyframe_weight` times as often
    /// as the others (empty: none is).
    pub keyframe: Vec<bool>,
}

impl Dataset {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.branch.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.branch.is_empty()
    }
}

/// Per-input standardisation, fitted on the training samples and stored with the model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// Means.
    pub mean: Vec<f32>,
    /// Standard deviations (1 for constant inputs).
    pub std: Vec<f32>,
}

impl Normalizer {
    /// Fits the mean and standard deviation of each input over the rows `rows` of `x`.
    pub fn fit(x: &[f32], inputs: usize, rows: &[usize]) -> Self {
        let n = rows.len().max(1) as f64;
        let mut mean = vec![0f64; inputs];
        for &r in rows {
            for (m, v) in mean.iter_mut().zip(&x[r * inputs..(r + 1) * inputs]) {
                *m += *v as f64;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0f64; inputs];
        for &r in rows {
            for ((s, v), m) in var
                .iter_mut()
                .zip(&x[r * inputs..(r + 1) * inputs])
                .zip(&mean)
            {
                *s += (*v as f64 - m).powi(2);
            }
        }
        Self {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std: var
                .iter()
                .map(|&v| {
                    let s = (v / n).sqrt();
                    if s > 1e-6 {
                        s as f32
                    } else {
                        1.0
                    }
                })
                .collect(),
        }
    }

    /// Normalises `row` in place.
    #[inline]
    pub fn apply(&self, row: &mut [f32]) {
        for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
            *v = (*v - m) / s;
        }
    }
}

/// Hyperparameters, with defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Width of the shared hidden layer.
    pub trunk_hidden: usize,
    /// Width of each branch's hidden layer.
    pub branch_hidden: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Minibatch size.
    pub batch_size: usize,
    /// Upper bound on epochs.
    pub max_epochs: usize,
    /// Training samples drawn per epoch (all if larger than the training set).
    pub samples_per_epoch: usize,
    /// Stop after this many epochs without a validation improvement.
    pub patience: usize,
    /// Relative improvement that counts.
    pub min_improvement: f64,
    /// Fraction of groups held out for validation.
    pub validation_fraction: f64,
    /// Validation samples evaluated per epoch, at most.
    pub validation_samples: usize,
    /// Seed of initialisation, split and shuffling.
    pub seed: u64,
    /// Measure each output's error in half-ranges of its bounds (see docs/imitation.md).
    #[serde(default)]
    pub range_weighted_loss: bool,
    /// Weigh each output's error by these factors (overrides `range_weighted_loss`).
    #[serde(default)]
    pub output_weights: Option<Vec<f32>>,
    /// Decay the learning rate along a half cosine, minibatch by minibatch, from
    /// `learning_rate` to 0 at the end of `max_epochs` (off: constant).
    #[serde(default)]
    pub cosine_lr: bool,
    /// Draw each keyframe (`Dataset::keyframe`) this many times as often as the other samples
    /// (off: once). A decision the expert takes on one step of an episode is one sample among
    /// hundreds, and a network trained on the rest smooths it away (docs/imitation.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keyframe_weight: Option<usize>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            trunk_hidden: 128,
            branch_hidden: 64,
            learning_rate: 1e-3,
            batch_size: 256,
            max_epochs: 30,
            samples_per_epoch: 500_000,
            patience: 4,
            min_improvement: 0.005,
            validation_fraction: 0.1,
            validation_samples: 200_000,
            seed: 0,
            range_weighted_loss: false,
            output_weights: None,
            cosine_lr: false,
            keyframe_weight: None,
        }
    }
}

/// One epoch's figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss (Eq. 1) over the epoch's minibatches.
    pub train_loss: f64,
    /// Validation loss: the mean over branches of `validation_l1`.
    pub validation_loss: f64,
    /// Mean validation L1 per branch (NaN for a branch without validation samples).
    pub validation_l1: Vec<f64>,
    /// Wall time of the epoch, seconds.
    pub seconds: f64,
    /// Training samples per second.
    pub samples_per_sec: f64,
}

/// Progress reports for a progress bar.
#[derive(Clone, Copy, Debug)]
pub enum Progress {
    /// A minibatch finished: (epoch, batches done, batches in the epoch, running loss).
    Batch(usize, usize, usize, f64),
    /// An epoch finished.
    Epoch(usize, f64),
}

/// The trained network and how it got there.
#[derive(Clone, Debug)]
pub struct Trained {
    /// The network's shape.
    pub shape: NetworkShape,
    /// Input normalisation.
    pub normalizer: Normalizer,
    /// The best network (by validation loss), as plain arrays.
    pub model: InferenceMlp,
    /// The best network's safetensors bytes.
    pub weights: Vec<u8>,
    /// 1-based epoch of the best network.
    pub best_epoch: usize,
    /// Every epoch.
    pub log: Vec<EpochLog>,
    /// Whether early stopping ended training.
    pub stopped_early: bool,
}

/// A group's place in the validation split: uniform in [0, 1), a hash of (group, seed).
fn split_key(group: u64, seed: u64) -> f64 {
    let mut z = group ^ seed.rotate_left(29) ^ 0x9E37_79B9_7F4A_7C15;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// Groups (episodes) a branch needs for [`split`]: enough that the held-out fraction is at
/// least one group (`⌈1 / validation_fraction⌉`), and never fewer than two (one to train on,
/// one to validate on).
pub fn groups_needed(validation_fraction: f64) -> usize {
    (1.0 / validation_fraction).ceil().max(2.0) as usize
}

/// Which samples train and which validate.
#[derive(Clone, Debug, PartialEq)]
pub struct Split {
    /// Training rows, ascending.
    pub train: Vec<usize>,
    /// Validation rows, ascending.
    pub validation: Vec<usize>,
}

/// The validation split, by group: a group is held out when its hash key is below
/// `validation_fraction`, so membership does not depend on the other groups. Every branch must
/// have [`groups_needed`] groups, and ends with at least one group on each side: a branch the
/// hash left without a validation group gives up its lowest-key group (without a training
/// group, its highest-key one). A branch without validation samples would have no validation
/// L1, and so a model card that cannot say how good that branch is.
pub fn split(data: &Dataset, branches: usize, config: &TrainConfig) -> Result<Split, LearnError> {
    let f = config.validation_fraction;
    if !(f > 0.0 && f < 1.0) {
        return Err(LearnError::Data(format!(
            "validation_fraction must be in (0, 1), got {f}"
        )));
    }
    let needed = groups_needed(f);
    let mut per_branch: Vec<std::collections::BTreeSet<u64>> = vec![Default::default(); branches];
    for (&b, &g) in data.branch.iter().zip(&data.group) {
        if let Some(set) = per_branch.get_mut(b as usize) {
            set.insert(g);
        }
    }
    let mut held_out: std::collections::HashMap<u64, bool> = per_branch
        .iter()
        .flatten()
        .map(|&g| (g, split_key(g, config.seed) < f))
        .collect();
    for (branch, groups) in per_branch.iter().enumerate() {
        if groups.len() < needed {
            return Err(LearnError::TooFewGroups {
                branch,
                groups: groups.len(),
                needed,
            });
        }
        let key = |g: &&u64| split_key(**g, config.seed);
        let by_key = |a: &&u64, b: &&u64| key(a).total_cmp(&key(b));
        if !groups.iter().any(|g| held_out[g]) {
            let g = groups.iter().min_by(by_key).expect("non-empty");
            held_out.insert(*g, true);
        }
        if groups.iter().all(|g| held_out[g]) {
            let g = groups.iter().max_by(by_key).expect("non-empty");
            held_out.insert(*g, false);
        }
    }
    let (validation, train): (Vec<usize>, Vec<usize>) =
        (0..data.len()).partition(|&r| held_out[&data.group[r]]);
    // A group spanning branches could have been moved for one branch at another's expense.
    for branch in 0..branches {
        let sides = [&train, &validation]
            .map(|rows| rows.iter().any(|&r| data.branch[r] as usize == branch));
        if sides != [true, true] {
            return Err(LearnError::Data(format!(
                "branch {branch} has no {} samples: its groups are shared with other branches",
                if sides[0] { "validation" } else { "training" }
            )));
        }
    }
    Ok(Split { train, validation })
}

/// The network's heads: how many branches, and the bounds of each output.
#[derive(Clone, Debug, PartialEq)]
pub struct Heads {
    /// Number of branches (modes); 1 for the plain baseline.
    pub branches: usize,
    /// Lower bound of each output.
    pub low: Vec<f32>,
    /// Upper bound of each output.
    pub high: Vec<f32>,
}

/// Where checkpoints go, and whether to continue from the one there.
#[derive(Clone, Copy, Debug, Default)]
pub struct Checkpointing<'a> {
    /// Directory for the state after every epoch (written atomically); none: no checkpoints.
    pub dir: Option<&'a Path>,
    /// Continue from the checkpoint in `dir`. The Adam moments restart; everything else —
    /// weights, epoch, best model, patience, log — is restored.
    pub resume: bool,
    /// What the caller trains on (e.g. its data files and their hashes), recorded in the
    /// checkpoint beside the training data's own fingerprint; a resume must present the same.
    pub provenance: Option<&'a checkpoint::Provenance>,
}

/// The training samples' fingerprint: their number and the SHA-256 of every input, output,
/// branch and group, in order (other or reordered data files give another), and of the
/// keyframe marks where `config` weights them.
pub(crate) fn fingerprint(data: &Dataset, config: &TrainConfig) -> String {
    let mut bytes = Vec::with_capacity((data.x.len() + data.y.len()) * 4 + data.len() * 9);
    bytes.extend(data.x.iter().flat_map(|v| v.to_le_bytes()));
    bytes.extend(data.y.iter().flat_map(|v| v.to_le_bytes()));
    bytes.extend(data.branch.iter().copied());
    bytes.extend(data.group.iter().flat_map(|g| g.to_le_bytes()));
    // Unweighted marks change nothing, so a checkpoint trained without them still resumes.
    if config.keyframe_weight.is_some_and(|w| w > 1) {
        bytes.extend(data.keyframe.iter().map(|&k| u8::from(k)));
    }
    format!(
        "{} samples, sha256 {}",
        data.len(),
        nearmiss_output::sha256(&bytes)
    )
}

/// Trains a network with the given heads on `data`.
pub fn train(
    data: &Dataset,
    heads: &Heads,
    config: &TrainConfig,
    checkpoints: Checkpointing<'_>,
    mut on_progress: impl FnMut(Progress),
) -> Result<Trained, LearnError> {
    let (branches, low, high) = (heads.branches, heads.low.as_slice(), heads.high.as_slice());
    let (checkpoint_dir, resume) = (checkpoints.dir, checkpoints.resume);
    let (d, a) = (data.inputs, data.outputs);
    if data.is_empty() {
        return Err(LearnError::Data("no training samples".into()));
    }
    if data.x.len() != data.len() * d
        || data.y.len() != data.len() * a
        || low.len() != a
        || high.len() != a
    {
        return Err(LearnError::Data("inconsistent dataset dimensions".into()));
    }
    if let Some(b) = data.branch.iter().find(|&&b| b as usize >= branches) {
        return Err(LearnError::Data(format!(
            "branch index {b} with only {branches} branches"
        )));
    }
    if data.group.len() != data.len() {
        return Err(LearnError::Data("inconsistent dataset dimensions".into()));
    }
    let Split {
        train: train_rows,
        validation: mut val_rows,
    } = split(data, branches, config)?;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    if val_rows.len() > config.validation_samples {
        val_rows.shuffle(&mut rng);
        let dropped = val_rows.split_off(config.validation_samples.max(1));
        // A branch with few validation samples among many could lose them all to the cut:
        // give it back some of its own, so every branch keeps a validation L1.
        for b in 0..branches as u8 {
            if !val_rows.iter().any(|&r| data.branch[r] == b) {
                let share = (config.validation_samples / branches).max(1);
                val_rows.extend(dropped.iter().filter(|&&r| data.branch[r] == b).take(share));
            }
        }
        val_rows.sort_unstable();
    }
    let normalizer = Normalizer::fit(&data.x, d, &train_rows);
    let shape = NetworkShape {
        inputs: d,
        trunk_hidden: config.trunk_hidden,
        branch_hidden: config.branch_hidden,
        branches,
        output_low: low.to_vec(),
        output_high: high.to_vec(),
    };
    // Training runs on the hand-written gradient (branched_gradient.rs); burn holds the
    // initialisation and writes the weights.
    let device = crate::default_device();
    let mut net = BranchedMlp::new(&shape, config.seed, &device);
    let mut state = Checkpoint::default();
    let provenance = match checkpoint_dir {
        Some(_) => {
            let mut p = checkpoints.provenance.cloned().unwrap_or_default();
            p.push("training data", fingerprint(data, config));
            p
        }
        None => checkpoint::Provenance::default(),
    };
    if resume {
        let dir = checkpoint_dir
            .ok_or_else(|| LearnError::Data("--resume needs a checkpoint directory".into()))?;
        state = checkpoint::load(dir, &shape, config, &provenance)?;
        net = checkpoint::weights_into(net, &state.weights)?;
    }
    let mut flat = FlatBranchedMlp::from_network(&net, &shape);
    // A resumed run starts Adam's moments afresh (the checkpoint holds weights, not moments).
    let mut optim = Adam::new(flat.params.len());
    let (mut ws, mut grad) = (Workspace::default(), Vec::new());
    let (mut bx, mut by, mut starts) = (Vec::new(), Vec::new(), Vec::new());

    // Normalised inputs, once.
    let mut x = data.x.clone();
    for row in x.chunks_mut(d) {
        normalizer.apply(row);
    }
    // With `range_weighted_loss`, each output's error is measured in half-ranges of its bounds,
    // so that steering (a range of 1 rad) and acceleration (5.5 m/s²) count alike; with
    // `output_weights`, by the given factors; otherwise Eq. (1) as written.
    let weights: Vec<f32> = match &config.output_weights {
        Some(w) if w.len() == a => w.clone(),
        Some(w) => {
            return Err(LearnError::Data(format!(
                "{} output weights for {a} outputs",
                w.len()
            )))
        }
        None => low
            .iter()
            .zip(high)
            .map(|(l, h)| {
                if config.range_weighted_loss {
                    2.0 / (h - l).max(1e-6)
                } else {
                    1.0
                }
            })
            .collect(),
    };
    let train_rows = weighted_rows(train_rows, data, config)?;
    let per_epoch = config.samples_per_epoch.min(train_rows.len()).max(1);
    let batches = per_epoch.div_ceil(config.batch_size);
    let mut stopped_early = false;
    let mut best: Option<(InferenceMlp, Vec<u8>)> = match &state.best_weights {
        Some(w) => {
            let b = checkpoint::weights_into(BranchedMlp::new(&shape, 0, &device), w)?;
            Some((InferenceMlp::from_network(&b, &shape), w.clone()))
        }
        None => None,
    };
    while state.epoch < config.max_epochs {
        let epoch = state.epoch + 1;
        let start = Instant::now();
        let order = epoch_order(&train_rows, config.seed, epoch, per_epoch);
        let mut loss_sum = 0.0;
        for (bi, chunk) in order.chunks(config.batch_size).enumerate() {
            let layout = (d, a, branches);
            sort_batch(
                chunk,
                &x,
                &data.y,
                &data.branch,
                layout,
                &mut bx,
                &mut by,
                &mut starts,
            );
            let batch = SortedBatch {
                x: &bx,
                y: &by,
                starts: &starts,
            };
            let value = flat.gradient(&batch, &weights, &mut ws, &mut grad);
            if !value.is_finite() {
                return Err(LearnError::Diverged { epoch });
            }
            loss_sum += value;
            optim.step(
                &mut flat.params,
                &grad,
                learning_rate(config, epoch, batches, bi),
            );
            if bi % 64 == 0 || bi + 1 == batches {
                on_progress(Progress::Batch(
                    epoch,
                    bi + 1,
                    batches,
                    loss_sum / (bi + 1) as f64,
                ));
            }
        }
        let fast = flat.inference();
        let validation_l1 = validate(&fast, &x, data, &val_rows, branches);
        let present: Vec<f64> = validation_l1
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .collect();
        let validation_loss = present.iter().sum::<f64>() / present.len().max(1) as f64;
        let seconds = start.elapsed().as_secs_f64();
        state.log.push(EpochLog {
            epoch,
            train_loss: loss_sum / batches as f64,
            validation_loss,
            validation_l1,
            seconds,
            samples_per_sec: per_epoch as f64 / seconds,
        });
        on_progress(Progress::Epoch(epoch, validation_loss));
        let weights = checkpoint::weights_bytes(&flat.to_network(&device))?;
        if state.record_epoch(epoch, validation_loss, weights, config.min_improvement) {
            best = Some((fast, state.weights.clone()));
        }
        if let Some(dir) = checkpoint_dir {
            checkpoint::save(dir, &state, &shape, config, &provenance)?;
        }
        if state.since_best >= config.patience {
            stopped_early = true;
            break;
        }
    }
    let (model, weights) = best.ok_or_else(|| {
        LearnError::Data("no epoch was trained (max_epochs reached before)".into())
    })?;
    Ok(Trained {
        shape,
        normalizer,
        model,
        weights,
        best_epoch: state.best_epoch,
        log: state.log,
        stopped_early,
    })
}

/// The training rows with every keyframe among them repeated to `keyframe_weight` copies in
/// all, so that an epoch draws it that many times as often as a sample that is not one.
pub(crate) fn weighted_rows(
    rows: Vec<usize>,
    data: &Dataset,
    config: &TrainConfig,
) -> Result<Vec<usize>, LearnError> {
    let weight = match config.keyframe_weight {
        None | Some(1) => return Ok(rows),
        Some(0) => {
            return Err(LearnError::Data(
                "keyframe_weight must be at least 1".into(),
            ))
        }
        Some(w) => w,
    };
    if data.keyframe.len() != data.len() {
        return Err(LearnError::Data(format!(
            "keyframe_weight {weight} given, but {} of {} samples are marked as keyframes or not",
            data.keyframe.len(),
            data.len()
        )));
    }
    let keyframes: Vec<usize> = rows.iter().copied().filter(|&r| data.keyframe[r]).collect();
    let mut out = rows;
    for _ in 1..weight {
        out.extend_from_slice(&keyframes);
    }
    Ok(out)
}

/// The training rows of epoch `epoch` (1-based), shuffled by a stream of (seed, epoch), the
/// first `per_epoch` of them.
pub(crate) fn epoch_order(rows: &[usize], seed: u64, epoch: usize, per_epoch: usize) -> Vec<usize> {
    let mut order = rows.to_vec();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(
        seed ^ (epoch as u64).wrapping_mul(0xA24B_AED4_963E_E407),
    ));
    order.truncate(per_epoch);
    order
}

/// The learning rate of minibatch `batch` of epoch `epoch` (1-based) of `batches`: constant, or
/// along a half cosine from `learning_rate` to 0 at the end of `max_epochs`.
pub(crate) fn learning_rate(
    config: &TrainConfig,
    epoch: usize,
    batches: usize,
    batch: usize,
) -> f64 {
    if config.cosine_lr {
        let done = ((epoch - 1) * batches + batch) as f64;
        let total = (config.max_epochs * batches) as f64;
        0.5 * config.learning_rate * (1.0 + (std::f64::consts::PI * done / total).cos())
    } else {
        config.learning_rate
    }
}

/// Mean L1 per branch over the validation rows (inputs already normalised), a batch of rows
/// at a time (the batched forward is about 3.5 times the one-sample one, and validation was a
/// third of a quick-preset epoch).
fn validate(
    model: &InferenceMlp,
    x: &[f32],
    data: &Dataset,
    rows: &[usize],
    branches: usize,
) -> Vec<f64> {
    const BATCH: usize = 1024;
    let (d, a) = (data.inputs, data.outputs);
    let mut sum = vec![0f64; branches];
    let mut count = vec![0usize; branches];
    let (mut bx, mut branch, mut out) = (Vec::new(), Vec::new(), vec![0f32; BATCH * a]);
    let mut scratch = BatchScratch::default();
    for chunk in rows.chunks(BATCH) {
        bx.clear();
        branch.clear();
        for &r in chunk {
            bx.extend_from_slice(&x[r * d..(r + 1) * d]);
            branch.push(data.branch[r] as usize);
        }
        model.forward_batch(&bx, &branch, &mut out[..chunk.len() * a], &mut scratch);
        for ((&r, &b), pred) in chunk.iter().zip(&branch).zip(out.chunks_exact(a)) {
            sum[b] += pred
                .iter()
                .zip(&data.y[r * a..(r + 1) * a])
                .map(|(p, t)| (p - t).abs() as f64)
                .sum::<f64>();
            count[b] += 1;
        }
    }
    sum.iter()
        .zip(&count)
        .map(|(s, &c)| if c > 0 { s / c as f64 } else { f64::NAN })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::prelude::Device;

    /// Two branches with opposite targets: a branched network fits both, which a single
    /// output could not.
    fn toy(n: usize) -> Dataset {
        let mut ds = Dataset {
            inputs: 2,
            outputs: 1,
            ..Default::default()
        };
        for i in 0..n {
            let u = (i % 97) as f32 / 97.0 * 2.0 - 1.0;
            let b = (i % 2) as u8;
            ds.x.extend_from_slice(&[u, 0.5]);
            ds.y.push(if b == 0 { 0.8 * u } else { -0.8 * u });
            ds.branch.push(b);
            ds.group.push((i / 10) as u64);
        }
        ds
    }

    #[test]
    fn keyframes_are_drawn_weight_times_as_often() {
        let mut ds = toy(1000);
        ds.keyframe = (0..1000).map(|i| i % 50 == 0).collect();
        let c = TrainConfig {
            keyframe_weight: Some(10),
            ..config()
        };
        let rows: Vec<usize> = (0..1000).filter(|r| r % 3 != 0).collect();
        let weighted = weighted_rows(rows.clone(), &ds, &c).unwrap();
        let order = epoch_order(&weighted, 7, 1, weighted.len());
        let mut drawn = vec![0usize; 1000];
        for r in order {
            drawn[r] += 1;
        }
        for (r, &times) in drawn.iter().enumerate() {
            let expected = match (r % 3 != 0, r % 50 == 0) {
                (false, _) => 0,
                (true, true) => 10,
                (true, false) => 1,
            };
            assert_eq!(times, expected, "row {r}");
        }
        // Off (or 1): the rows as they are, marked or not.
        for w in [None, Some(1)] {
            let c = TrainConfig {
                keyframe_weight: w,
                ..config()
            };
            assert_eq!(weighted_rows(rows.clone(), &ds, &c).unwrap(), rows);
        }
        // A weight of 0, or a weight without marks for every sample, is refused.
        let zero = TrainConfig {
            keyframe_weight: Some(0),
            ..config()
        };
        assert!(weighted_rows(rows.clone(), &ds, &zero).is_err());
        ds.keyframe.pop();
        assert!(weighted_rows(rows, &ds, &c).is_err());
        assert!(matches!(
            fit(&toy(1000), &c, None, false),
            Err(LearnError::Data(m)) if m.contains("keyframe")
        ));
    }

    fn config() -> TrainConfig {
        TrainConfig {
            trunk_hidden: 16,
            branch_hidden: 16,
            max_epochs: 12,
            samples_per_epoch: 4000,
            learning_rate: 3e-3,
            ..Default::default()
        }
    }

    fn fit(
        ds: &Dataset,
        c: &TrainConfig,
        dir: Option<&Path>,
        resume: bool,
    ) -> Result<Trained, LearnError> {
        let heads = Heads {
            branches: 2,
            low: vec![-1.0],
            high: vec![1.0],
        };
        train(
            ds,
            &heads,
            c,
            Checkpointing {
                dir,
                resume,
                provenance: None,
            },
            |_| {},
        )
    }

    #[test]
    fn learns_two_opposite_branches() {
        let t = fit(&toy(4000), &config(), None, false).unwrap();
        let last = t.log.last().unwrap();
        assert!(last.validation_loss < 0.1, "{:?}", t.log);
        let mut out = [0f32];
        let mut x = [0.5f32, 0.5];
        t.normalizer.apply(&mut x);
        t.model.forward(&x, 0, &mut out);
        assert!((out[0] - 0.4).abs() < 0.15, "{out:?}");
        t.model.forward(&x, 1, &mut out);
        assert!((out[0] + 0.4).abs() < 0.15, "{out:?}");
    }

    /// With the cosine schedule the network still learns, and the steps shrink towards the end:
    /// the last epoch moves the validation loss far less than the first ones.
    #[test]
    fn cosine_schedule_learns_and_settles() {
        let c = TrainConfig {
            cosine_lr: true,
            patience: 100,
            ..config()
        };
        let t = fit(&toy(4000), &c, None, false).unwrap();
        let losses: Vec<f64> = t.log.iter().map(|e| e.validation_loss).collect();
        assert!(
            losses.len() == c.max_epochs && losses[losses.len() - 1] < 0.1,
            "{losses:?}"
        );
        let (first, last) = (losses[0] - losses[1], (losses[10] - losses[11]).abs());
        assert!(last < 0.1 * first.abs(), "{losses:?}");
        let constant = fit(
            &toy(4000),
            &TrainConfig {
                patience: 100,
                ..config()
            },
            None,
            false,
        );
        assert_ne!(
            constant.unwrap().log.last().unwrap().validation_loss,
            losses[11]
        );
    }

    #[test]
    fn deterministic_for_a_seed() {
        let ds = toy(2000);
        let c = TrainConfig {
            max_epochs: 2,
            ..config()
        };
        let (a, b) = (
            fit(&ds, &c, None, false).unwrap(),
            fit(&ds, &c, None, false).unwrap(),
        );
        // Byte-identical files, not only equal weights (burn orders its header by hash).
        assert_eq!(a.model, b.model);
        assert_eq!(a.weights, b.weights);
        assert_eq!(a.log.len(), b.log.len());
        assert_eq!(a.log[1].train_loss, b.log[1].train_loss);
    }

    #[test]
    fn resume_continues_from_the_checkpoint() {
        let dir =
            std::env::temp_dir().join(format!("nearmiss-learn-resume-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let ds = toy(2000);
        let two = TrainConfig {
            max_epochs: 2,
            patience: 100,
            ..config()
        };
        let first = fit(&ds, &two, Some(&dir), false).unwrap();
        assert_eq!(first.log.len(), 2);
        let four = TrainConfig {
            max_epochs: 4,
            ..two.clone()
        };
        let resumed = fit(&ds, &four, Some(&dir), true).unwrap();
        assert_eq!(resumed.log.len(), 4, "epochs 1–2 restored, 3–4 trained");
        assert_eq!(resumed.log[..2], first.log[..]);
        // A checkpoint of another shape is refused.
        let other = TrainConfig {
            trunk_hidden: 8,
            ..four
        };
        assert!(fit(&ds, &other, Some(&dir), true).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// `groups` groups per branch of 5 samples each.
    fn grouped(groups: &[usize]) -> Dataset {
        let mut ds = Dataset {
            inputs: 2,
            outputs: 1,
            ..Default::default()
        };
        let mut id = 0u64;
        for (b, &n) in groups.iter().enumerate() {
            for _ in 0..n {
                for k in 0..5 {
                    ds.x.extend_from_slice(&[k as f32 / 5.0, b as f32]);
                    ds.y.push(if b == 0 { 0.5 } else { -0.5 });
                    ds.branch.push(b as u8);
                    ds.group.push(id);
                }
                id += 1;
            }
        }
        ds
    }

    /// Every branch with enough groups gets training and validation samples, whatever the
    /// seed; the hash alone left some branch of 10–30 groups without validation for many seeds.
    #[test]
    fn every_branch_is_split_into_training_and_validation() {
        let mut hash_alone_failed = 0;
        for seed in 0..200 {
            for n in [10, 11, 20, 25, 30] {
                let ds = grouped(&[n, n]);
                let c = TrainConfig { seed, ..config() };
                let s = split(&ds, 2, &c).unwrap();
                for b in 0..2u8 {
                    assert!(s.train.iter().any(|&r| ds.branch[r] == b), "seed {seed}");
                    assert!(
                        s.validation.iter().any(|&r| ds.branch[r] == b),
                        "seed {seed}"
                    );
                }
                // Whole groups on one side.
                for &r in &s.validation {
                    assert!(!s.train.iter().any(|&t| ds.group[t] == ds.group[r]));
                }
                assert_eq!(s.train.len() + s.validation.len(), ds.len());
                hash_alone_failed += (0..2u8)
                    .filter(|&b| {
                        !(0..ds.len())
                            .any(|r| ds.branch[r] == b && split_key(ds.group[r], seed) < 0.1)
                    })
                    .count();
            }
        }
        assert!(
            hash_alone_failed > 100,
            "the case this guards against occurs"
        );
        // With many groups the hash split is kept as it was.
        let ds = grouped(&[400, 400]);
        let s = split(&ds, 2, &config()).unwrap();
        assert!(s
            .validation
            .iter()
            .all(|&r| split_key(ds.group[r], 0) < 0.1));
    }

    #[test]
    fn a_branch_without_enough_groups_is_refused_before_training() {
        assert_eq!(groups_needed(0.1), 10);
        assert_eq!(groups_needed(0.5), 2);
        assert_eq!(groups_needed(0.9), 2);
        for (groups, bad) in [(vec![20, 0], 1), (vec![3, 20], 0), (vec![20, 9], 1)] {
            let ds = grouped(&groups);
            match split(&ds, 2, &config()) {
                Err(LearnError::TooFewGroups {
                    branch,
                    groups: g,
                    needed: 10,
                }) => {
                    assert_eq!((branch, g), (bad, groups[bad]));
                }
                other => panic!("{groups:?}: {other:?}"),
            }
            assert!(matches!(
                fit(&ds, &config(), None, false),
                Err(LearnError::TooFewGroups { .. })
            ));
        }
        assert!(split(&grouped(&[10, 10]), 2, &config()).is_ok());
        for f in [0.0, 1.0, f64::NAN, -0.5] {
            let c = TrainConfig {
                validation_fraction: f,
                ..config()
            };
            assert!(split(&grouped(&[20, 20]), 2, &c).is_err(), "{f}");
        }
    }

    /// Few groups per branch still give a finite validation L1 for every branch, every epoch.
    #[test]
    fn few_groups_give_every_branch_a_validation_l1() {
        let c = TrainConfig {
            max_epochs: 2,
            samples_per_epoch: 200,
            ..config()
        };
        for seed in 0..4 {
            let t = fit(
                &grouped(&[12, 20]),
                &TrainConfig { seed, ..c.clone() },
                None,
                false,
            )
            .unwrap();
            for e in &t.log {
                assert!(e.validation_l1.iter().all(|v| v.is_finite()), "{e:?}");
            }
        }
    }

    #[test]
    fn resume_refuses_other_or_reordered_data() {
        let dir = std::env::temp_dir().join(format!("nearmiss-learn-other-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let two = TrainConfig {
            max_epochs: 2,
            patience: 100,
            ..config()
        };
        fit(&toy(2000), &two, Some(&dir), false).unwrap();
        let four = TrainConfig {
            max_epochs: 4,
            ..two
        };
        // Other data (more samples), and the same samples in another order.
        let mut reordered = toy(2000);
        reordered.x.swap(0, 2);
        reordered.x.swap(1, 3);
        reordered.y.swap(0, 1);
        reordered.branch.swap(0, 1);
        for ds in [toy(2400), reordered] {
            let err = fit(&ds, &four, Some(&dir), true).unwrap_err();
            assert!(matches!(err, LearnError::ResumeMismatch { .. }), "{err}");
            assert!(
                err.to_string().contains("training data: was 2000 samples"),
                "{err}"
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn checkpoints_are_whole_whatever_a_kill_interrupts() {
        let dir = std::env::temp_dir().join(format!("nearmiss-learn-torn-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let ds = toy(2000);
        let two = TrainConfig {
            max_epochs: 2,
            patience: 100,
            ..config()
        };
        fit(&ds, &two, Some(&dir), false).unwrap();
        let names = |dir: &Path| {
            let mut n: Vec<String> = std::fs::read_dir(dir)
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            n.sort();
            n
        };
        let files = names(&dir);
        assert!(
            files.contains(&"weights-2.safetensors".to_string()),
            "{files:?}"
        );
        assert!(
            !files.contains(&"weights-1.safetensors".to_string()),
            "{files:?}"
        );
        // A kill after the next epoch's weights but before its metadata: the directory holds
        // epoch 3's weights beside epoch 2's metadata, and a resume continues from epoch 2.
        let mut bytes = std::fs::read(dir.join("weights-2.safetensors")).unwrap();
        std::fs::write(dir.join("weights-3.safetensors"), &bytes).unwrap();
        let three = TrainConfig {
            max_epochs: 3,
            ..two.clone()
        };
        let resumed = fit(&ds, &three, Some(&dir), true).unwrap();
        assert_eq!(resumed.log.len(), 3);
        // Weights that do not match the hash the metadata names are refused.
        let last = bytes.len() - 1;
        bytes[last] ^= 0x55;
        std::fs::write(dir.join("weights-3.safetensors"), &bytes).unwrap();
        let four = TrainConfig {
            max_epochs: 4,
            ..two
        };
        let err = fit(&ds, &four, Some(&dir), true).unwrap_err();
        assert!(err.to_string().contains("does not match the hash"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn equal_weights_give_equal_bytes() {
        let shape = NetworkShape {
            inputs: 3,
            trunk_hidden: 4,
            branch_hidden: 4,
            branches: 2,
            output_low: vec![-1.0, -1.0],
            output_high: vec![1.0, 1.0],
        };
        let net = BranchedMlp::new(&shape, 7, &Device::flex());
        let first = checkpoint::weights_bytes(&net).unwrap();
        // burn keeps its header in a HashMap (a new random order per map): many saves.
        for _ in 0..16 {
            assert_eq!(checkpoint::weights_bytes(&net).unwrap(), first);
        }
        let n = u64::from_le_bytes(first[..8].try_into().unwrap()) as usize;
        assert_eq!(n % 8, 0);
        let header: serde_json::Value = serde_json::from_slice(&first[8..8 + n]).unwrap();
        assert!(header.is_object());
        // And they load.
        checkpoint::weights_into(BranchedMlp::new(&shape, 0, &Device::flex()), &first).unwrap();
    }

    #[test]
    fn bad_data_is_an_error() {
        let wrong_weights = TrainConfig {
            output_weights: Some(vec![1.0, 2.0]),
            ..config()
        };
        assert!(
            fit(&toy(100), &wrong_weights, None, false).is_err(),
            "two weights for one output"
        );
        let mut ds = toy(100);
        ds.branch[3] = 5;
        assert!(fit(&ds, &config(), None, false).is_err());
        assert!(fit(&Dataset::default(), &config(), None, false).is_err());
    }
}

//! Imitation learning of a [`CameraNetwork`] from camera images and the ego's state: the same
//! loss (Eq. 1), validation split by episode, early stopping and learning-rate schedule as the
//! state-based trainer ([`crate::imitation`]), over minibatches of images.

use crate::adam::Adam;
use crate::branched_gradient::branch_order;
use crate::camera_gradient::{CameraBatch, CameraWorkspace, FlatCameraNetwork};
use crate::camera_network::{CameraNetwork, CameraShape, ConvLayer, ImageShape, DQN_LAYERS};
use crate::checkpoint::{self, Checkpoint};
use crate::error::LearnError;
use crate::imitation::{
    epoch_order, fingerprint, learning_rate, split, weighted_rows, Checkpointing, Dataset,
    EpochLog, Heads, Normalizer, Progress, Split, TrainConfig,
};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// Training samples with images: the state part as a [`Dataset`] (its `x` is the state input,
/// e.g. the ego's location and velocity), and per camera every sample's image.
#[derive(Clone, Debug, Default)]
pub struct CameraDataset {
    /// State inputs, targets, branches and groups.
    pub state: Dataset,
    /// Every camera's image shape, in order.
    pub images: Vec<ImageShape>,
    /// Per camera, the samples' images concatenated (`len × shape.len()` bytes, H × W × C).
    pub pixels: Vec<Vec<u8>>,
}

impl CameraDataset {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.state.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.state.is_empty()
    }
}

/// The layers of a camera network (the rest of its shape comes from the data and heads).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraLayers {
    /// Each camera encoder's convolutions.
    pub convs: Vec<ConvLayer>,
    /// Width of each camera's feature layer.
    pub image_features: usize,
    /// Width of the state encoder.
    pub state_features: usize,
}

impl Default for CameraLayers {
    fn default() -> Self {
        Self {
            convs: DQN_LAYERS.to_vec(),
            image_features: 128,
            state_features: 64,
        }
    }
}

/// The trained camera network and how it got there.
#[derive(Debug)]
pub struct CameraTrained {
    /// The network's shape.
    pub shape: CameraShape,
    /// Normalisation of the state input.
    pub normalizer: Normalizer,
    /// The best network (by validation loss).
    pub network: FlatCameraNetwork,
    /// The best network's safetensors bytes.
    pub weights: Vec<u8>,
    /// 1-based epoch of the best network.
    pub best_epoch: usize,
    /// Every epoch.
    pub log: Vec<EpochLog>,
    /// Whether early stopping ended training.
    pub stopped_early: bool,
}

/// A minibatch gathered in branch order: per camera the images, the normalised states, the
/// targets, and where each branch's rows start.
#[derive(Default)]
struct Gathered {
    order: Vec<usize>,
    starts: Vec<usize>,
    images: Vec<Vec<u8>>,
    state: Vec<f32>,
    y: Vec<f32>,
}

impl Gathered {
    /// `rows` of `data` (normalised states `x`) sorted by branch.
    fn gather(&mut self, data: &CameraDataset, x: &[f32], rows: &[usize], branches: usize) {
        let s = &data.state;
        let (d, a) = (s.inputs, s.outputs);
        branch_order(rows, &s.branch, branches, &mut self.order, &mut self.starts);
        self.images.resize(data.images.len(), Vec::new());
        for ((dst, shape), pixels) in self.images.iter_mut().zip(&data.images).zip(&data.pixels) {
            let len = shape.len();
            dst.clear();
            for &r in &self.order {
                dst.extend_from_slice(&pixels[r * len..(r + 1) * len]);
            }
        }
        self.state.clear();
        self.y.clear();
        for &r in &self.order {
            self.state.extend_from_slice(&x[r * d..(r + 1) * d]);
            self.y.extend_from_slice(&s.y[r * a..(r + 1) * a]);
        }
    }

    fn images(&self) -> Vec<&[u8]> {
        self.images.iter().map(Vec::as_slice).collect()
    }
}

fn check(data: &CameraDataset, heads: &Heads) -> Result<(), LearnError> {
    let s = &data.state;
    let bad = |m: &str| Err(LearnError::Data(m.into()));
    if data.is_empty() {
        return bad("no training samples");
    }
    if s.x.len() != s.len() * s.inputs
        || s.y.len() != s.len() * s.outputs
        || s.group.len() != s.len()
        || heads.low.len() != s.outputs
        || heads.high.len() != s.outputs
    {
        return bad("inconsistent dataset dimensions");
    }
    if data.images.is_empty() || data.images.len() != data.pixels.len() {
        return bad("a camera dataset needs every camera's images");
    }
    if data
        .images
        .iter()
        .zip(&data.pixels)
        .any(|(shape, p)| p.len() != s.len() * shape.len())
    {
        return bad("a camera's images do not match the number of samples");
    }
    if let Some(b) = s.branch.iter().find(|&&b| b as usize >= heads.branches) {
        return Err(LearnError::Data(format!(
            "branch index {b} with only {} branches",
            heads.branches
        )));
    }
    Ok(())
}

/// Trains a camera network with the given heads and layers on `data`. `config`'s
/// `branch_hidden`, learning rate, batch size, epochs, samples per epoch, patience, validation
/// and seed apply as in [`crate::train`] (its `trunk_hidden` does not: the encoders take its place),
/// and so do checkpoints: the state after every epoch, and a resume that continues from it (the
/// Adam moments restart) on the same data, images included. It trains on the CPU, on
/// [`crate::camera_gradient`]'s hand-written gradient, both halves of each minibatch in
/// parallel when rayon has two threads (the weights do not depend on the thread count).
pub fn train_camera(
    data: &CameraDataset,
    heads: &Heads,
    layers: &CameraLayers,
    config: &TrainConfig,
    checkpoints: Checkpointing<'_>,
    mut on_progress: impl FnMut(Progress),
) -> Result<CameraTrained, LearnError> {
    check(data, heads)?;
    let branches = heads.branches;
    let shape = CameraShape {
        images: data.images.clone(),
        layers: layers.convs.clone(),
        image_features: layers.image_features,
        state_inputs: data.state.inputs,
        state_features: layers.state_features,
        branch_hidden: config.branch_hidden,
        branches,
        output_low: heads.low.clone(),
        output_high: heads.high.clone(),
    };
    shape.check().map_err(LearnError::Data)?;
    let Split {
        train: train_rows,
        validation: mut val_rows,
    } = split(&data.state, branches, config)?;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    if val_rows.len() > config.validation_samples {
        val_rows.shuffle(&mut rng);
        val_rows.truncate(config.validation_samples.max(1));
        val_rows.sort_unstable();
    }
    let d = data.state.inputs;
    let normalizer = Normalizer::fit(&data.state.x, d, &train_rows);
    let mut x = data.state.x.clone();
    for row in x.chunks_mut(d) {
        normalizer.apply(row);
    }
    let mut net = FlatCameraNetwork::new(&shape, config.seed);
    let mut state = Checkpoint::default();
    let provenance = match checkpoints.dir {
        Some(_) => {
            let mut p = checkpoints.provenance.cloned().unwrap_or_default();
            p.push("training data", fingerprint(&data.state, config));
            p.push("images", images_fingerprint(data));
            p
        }
        None => checkpoint::Provenance::default(),
    };
    let device = crate::default_device();
    if checkpoints.resume {
        let dir = checkpoints
            .dir
            .ok_or_else(|| LearnError::Data("--resume needs a checkpoint directory".into()))?;
        state = checkpoint::load(dir, &shape, config, &provenance)?;
        let burn =
            checkpoint::weights_into(CameraNetwork::new(&shape, 0, &device), &state.weights)?;
        net = FlatCameraNetwork::from_network(&burn, &shape);
    }
    let mut adam = Adam::new(net.params.len());
    let ones = vec![1f32; data.state.outputs];
    let (mut ws, mut grad, mut g) = (CameraWorkspace::default(), Vec::new(), Gathered::default());
    let train_rows = weighted_rows(train_rows, &data.state, config)?;
    let per_epoch = config.samples_per_epoch.min(train_rows.len()).max(1);
    let batches = per_epoch.div_ceil(config.batch_size);
    let mut stopped_early = false;
    while state.epoch < config.max_epochs && state.since_best < config.patience {
        let epoch = state.epoch + 1;
        let start = Instant::now();
        let order = epoch_order(&train_rows, config.seed, epoch, per_epoch);
        let mut loss_sum = 0.0;
        for (bi, chunk) in order.chunks(config.batch_size).enumerate() {
            g.gather(data, &x, chunk, branches);
            let images = g.images();
            let batch = CameraBatch {
                images: &images,
                state: &g.state,
                y: &g.y,
                starts: &g.starts,
            };
            let value = net.gradient(&batch, &ones, &mut ws, &mut grad);
            if !value.is_finite() {
                return Err(LearnError::Diverged { epoch });
            }
            loss_sum += value;
            adam.step(
                &mut net.params,
                &grad,
                learning_rate(config, epoch, batches, bi),
            );
            if bi % 16 == 0 || bi + 1 == batches {
                on_progress(Progress::Batch(
                    epoch,
                    bi + 1,
                    batches,
                    loss_sum / (bi + 1) as f64,
                ));
            }
        }
        let validation_l1 = validate(&net, data, &x, &val_rows, branches, (&mut ws, &mut g));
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
        let weights = checkpoint::weights_bytes(&net.to_network(&device))?;
        if !state.record_epoch(epoch, validation_loss, weights, config.min_improvement) {
            stopped_early = state.since_best >= config.patience;
        }
        if let Some(dir) = checkpoints.dir {
            checkpoint::save(dir, &state, &shape, config, &provenance)?;
        }
    }
    let (best_epoch, weights) = match state.best_weights {
        Some(w) => (state.best_epoch, w),
        None => {
            return Err(LearnError::Data(
                "no epoch was trained (max_epochs is 0)".into(),
            ))
        }
    };
    let best = checkpoint::weights_into(CameraNetwork::new(&shape, 0, &device), &weights)?;
    let network = FlatCameraNetwork::from_network(&best, &shape);
    Ok(CameraTrained {
        shape,
        normalizer,
        network,
        weights,
        best_epoch,
        log: state.log,
        stopped_early,
    })
}

/// The images' fingerprint: the SHA-256 of each camera's pixels.
fn images_fingerprint(data: &CameraDataset) -> String {
    let hashes: Vec<String> = data
        .pixels
        .iter()
        .map(|p| format!("sha256 {}", nearmiss_output::sha256(p)))
        .collect();
    hashes.join(", ")
}

/// Mean L1 per branch over the validation rows, in batches of 256.
fn validate(
    net: &FlatCameraNetwork,
    data: &CameraDataset,
    x: &[f32],
    rows: &[usize],
    branches: usize,
    (ws, g): (&mut CameraWorkspace, &mut Gathered),
) -> Vec<f64> {
    let a = data.state.outputs;
    let mut sum = vec![0f64; branches];
    let mut count = vec![0usize; branches];
    for chunk in rows.chunks(256) {
        g.gather(data, x, chunk, branches);
        let images = g.images();
        let features = net.features(&images, &g.state, chunk.len(), ws);
        let f = net.shape.features();
        for b in 0..branches {
            let (s, e) = (g.starts[b], g.starts[b + 1]);
            if e == s {
                continue;
            }
            let out = net.branch(b, &features[s * f..e * f], e - s, ws);
            sum[b] += out
                .iter()
                .zip(&g.y[s * a..e * a])
                .map(|(p, t)| (p - t).abs() as f64)
                .sum::<f64>();
            count[b] += e - s;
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

    /// Episodes of a synthetic driving task: the image shows one box (a car) or none; branch 0
    /// ("aggressive") always accelerates, branch 1 ("timid") brakes exactly when a box is in
    /// the lower half of the image. The state input carries nothing useful, so only a network
    /// that sees can fit the timid branch.
    fn synthetic(episodes: usize) -> CameraDataset {
        let im = ImageShape {
            height: 24,
            width: 24,
            channels: 1,
        };
        let mut data = CameraDataset {
            state: Dataset {
                inputs: 2,
                outputs: 1,
                ..Default::default()
            },
            images: vec![im],
            pixels: vec![Vec::new()],
        };
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        use rand::RngExt;
        for e in 0..episodes {
            for _ in 0..20 {
                let mut img = vec![0u8; im.len()];
                let near = rng.random::<bool>();
                let present = rng.random::<f32>() < 0.8;
                if present {
                    let r = if near {
                        rng.random_range(13..19)
                    } else {
                        rng.random_range(0..7)
                    };
                    let c = rng.random_range(0..18);
                    for y in r..r + 5 {
                        for xx in c..c + 6 {
                            img[y * 24 + xx] = 255;
                        }
                    }
                }
                let branch = (e % 2) as u8;
                let target = if branch == 0 || !(present && near) {
                    1.0
                } else {
                    -1.0
                };
                data.pixels[0].extend_from_slice(&img);
                data.state.x.extend_from_slice(&[rng.random::<f32>(), 0.5]);
                data.state.y.push(target);
                data.state.branch.push(branch);
                data.state.group.push(e as u64);
            }
        }
        data
    }

    fn layers() -> CameraLayers {
        CameraLayers {
            convs: vec![
                ConvLayer {
                    filters: 8,
                    kernel: 4,
                    stride: 2,
                },
                ConvLayer {
                    filters: 8,
                    kernel: 3,
                    stride: 2,
                },
            ],
            image_features: 32,
            state_features: 8,
        }
    }

    fn config() -> TrainConfig {
        TrainConfig {
            branch_hidden: 16,
            learning_rate: 2e-3,
            batch_size: 32,
            max_epochs: 8,
            samples_per_epoch: 2_000,
            patience: 8,
            validation_fraction: 0.2,
            ..Default::default()
        }
    }

    fn heads() -> Heads {
        Heads {
            branches: 2,
            low: vec![-1.0],
            high: vec![1.0],
        }
    }

    #[test]
    fn learns_to_brake_for_what_it_sees() {
        let data = synthetic(200);
        let t = train_camera(
            &data,
            &heads(),
            &layers(),
            &config(),
            Checkpointing::default(),
            |_| {},
        )
        .unwrap();
        let first = t.log[0].validation_l1[1];
        let best = t.log[t.best_epoch - 1].validation_l1.clone();
        eprintln!("timid validation L1: first epoch {first}, best {best:?}");
        // Timid's target is −1 on about 40 % of its samples: a blind constant is off by ~0.8.
        assert!(best[1] < 0.25 && best[0] < 0.1, "timid {first} → {best:?}");
        // The returned network is the best epoch's.
        let device = crate::default_device();
        let written = checkpoint::weights_bytes(&t.network.to_network(&device)).unwrap();
        assert_eq!(written, t.weights);
    }

    #[test]
    fn deterministic_for_a_seed() {
        let data = synthetic(40);
        let c = TrainConfig {
            max_epochs: 2,
            ..config()
        };
        let run = || {
            train_camera(
                &data,
                &heads(),
                &layers(),
                &c,
                Checkpointing::default(),
                |_| {},
            )
            .unwrap()
            .weights
        };
        assert_eq!(run(), run());
    }

    /// burn's CPU backend splits large convolutions and matrix products over rayon's threads
    /// (the workspace enables its `rayon` feature). It splits outputs, never a sum, so the
    /// weights must not depend on the thread count. The images are the study's size and the
    /// layers its default, so that the parallel paths are the ones taken.
    #[test]
    fn the_same_weights_whatever_the_thread_count() {
        use rand::RngExt;
        let im = ImageShape {
            height: 84,
            width: 84,
            channels: 1,
        };
        let samples = 300;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let data = CameraDataset {
            state: Dataset {
                inputs: 2,
                outputs: 1,
                x: (0..2 * samples).map(|_| rng.random::<f32>()).collect(),
                y: (0..samples).map(|_| rng.random_range(-1.0..1.0)).collect(),
                branch: (0..samples).map(|i| (i % 2) as u8).collect(),
                group: (0..samples).map(|i| (i / 10) as u64).collect(),
                keyframe: Vec::new(),
            },
            images: vec![im],
            pixels: vec![(0..samples * im.len())
                .map(|_| rng.random::<u8>())
                .collect()],
        };
        let c = TrainConfig {
            batch_size: 128,
            max_epochs: 1,
            samples_per_epoch: 256,
            ..config()
        };
        let weights = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                train_camera(
                    &data,
                    &heads(),
                    &CameraLayers::default(),
                    &c,
                    Checkpointing::default(),
                    |_| {},
                )
                .unwrap()
                .weights
            })
        };
        assert_eq!(weights(1), weights(2));
    }

    #[test]
    fn resume_continues_from_the_checkpoint_and_refuses_other_images() {
        let dir =
            std::env::temp_dir().join(format!("nearmiss-camera-resume-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let data = synthetic(40);
        let two = TrainConfig {
            max_epochs: 2,
            patience: 100,
            ..config()
        };
        let fit = |data: &CameraDataset, c: &TrainConfig, layers: &CameraLayers, resume: bool| {
            let checkpoints = Checkpointing {
                dir: Some(&dir),
                resume,
                provenance: None,
            };
            train_camera(data, &heads(), layers, c, checkpoints, |_| {})
        };
        let first = fit(&data, &two, &layers(), false).unwrap();
        // Nothing left to train: the same network back.
        let again = fit(&data, &two, &layers(), true).unwrap();
        assert_eq!(again.weights, first.weights);
        assert_eq!(again.log, first.log);
        let four = TrainConfig {
            max_epochs: 4,
            ..two
        };
        let resumed = fit(&data, &four, &layers(), true).unwrap();
        assert_eq!(resumed.log.len(), 4, "epochs 1–2 restored, 3–4 trained");
        assert_eq!(resumed.log[..2], first.log[..]);
        // One pixel changed: the same samples, other images.
        let mut other = data.clone();
        other.pixels[0][7] ^= 1;
        let e = fit(&other, &four, &layers(), true).unwrap_err();
        assert!(matches!(e, LearnError::ResumeMismatch { .. }), "{e}");
        assert!(e.to_string().contains("images: was sha256"), "{e}");
        // Another network.
        let mut wider = layers();
        wider.image_features = 48;
        let e = fit(&data, &four, &wider, true).unwrap_err();
        assert!(e.to_string().contains("made for network"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn refuses_images_that_do_not_match_the_samples() {
        let mut data = synthetic(10);
        data.pixels[0].pop();
        let e = train_camera(
            &data,
            &heads(),
            &layers(),
            &config(),
            Checkpointing::default(),
            |_| {},
        )
        .unwrap_err();
        assert!(e.to_string().contains("images do not match"), "{e}");
    }
}

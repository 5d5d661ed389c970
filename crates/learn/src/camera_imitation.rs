//! Imitation learning of a [`CameraNetwork`] from camera images and the ego's state: the same
//! loss (Eq. 1), validation split by episode, early stopping and learning-rate schedule as the
//! state-based trainer ([`crate::imitation`]), over minibatches of images.

use crate::camera_network::{
    image_batch, CameraNetwork, CameraShape, ConvLayer, ImageShape, DQN_LAYERS,
};
use crate::checkpoint::{self, Checkpoint};
use crate::error::LearnError;
use crate::imitation::{
    epoch_order, fingerprint, learning_rate, split, weighted_rows, Checkpointing, Dataset,
    EpochLog, Heads, Normalizer, Progress, Split, TrainConfig,
};
use crate::network::branched_l1_loss;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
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
    /// The best network (by validation loss), on the inference device.
    pub network: CameraNetwork,
    /// The best network's safetensors bytes.
    pub weights: Vec<u8>,
    /// 1-based epoch of the best network.
    pub best_epoch: usize,
    /// Every epoch.
    pub log: Vec<EpochLog>,
    /// Whether early stopping ended training.
    pub stopped_early: bool,
}

/// The tensors of a minibatch: per camera the images, the normalised state, the targets and
/// each branch's mask with its count.
struct Batch {
    images: Vec<Tensor<4>>,
    state: Tensor<2>,
    target: Tensor<2>,
    masks: Vec<(Tensor<2>, usize)>,
}

fn batch(
    data: &CameraDataset,
    x: &[f32],
    rows: &[usize],
    branches: usize,
    device: &Device,
) -> Batch {
    let (d, a, n) = (data.state.inputs, data.state.outputs, rows.len());
    let images = data
        .images
        .iter()
        .zip(&data.pixels)
        .map(|(shape, pixels)| {
            let len = shape.len();
            let mut bytes = Vec::with_capacity(n * len);
            for &r in rows {
                bytes.extend_from_slice(&pixels[r * len..(r + 1) * len]);
            }
            image_batch(&bytes, *shape, device)
        })
        .collect();
    let mut bx = Vec::with_capacity(n * d);
    let mut by = Vec::with_capacity(n * a);
    let mut masks = vec![vec![0f32; n]; branches];
    let mut counts = vec![0usize; branches];
    for (k, &r) in rows.iter().enumerate() {
        bx.extend_from_slice(&x[r * d..(r + 1) * d]);
        by.extend_from_slice(&data.state.y[r * a..(r + 1) * a]);
        let b = data.state.branch[r] as usize;
        masks[b][k] = 1.0;
        counts[b] += 1;
    }
    Batch {
        images,
        state: Tensor::<2>::from_data(TensorData::new(bx, [n, d]), device),
        target: Tensor::<2>::from_data(TensorData::new(by, [n, a]), device),
        masks: masks
            .into_iter()
            .zip(counts)
            .map(|(m, c)| {
                (
                    Tensor::<2>::from_data(TensorData::new(m, [n, 1]), device),
                    c,
                )
            })
            .collect(),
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
/// Adam moments restart) on the same data, images included.
pub fn train_camera(
    data: &CameraDataset,
    heads: &Heads,
    layers: &CameraLayers,
    config: &TrainConfig,
    device: &Device,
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
    let train_device = device.clone().autodiff();
    let mut net = CameraNetwork::new(&shape, config.seed, &train_device);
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
    if checkpoints.resume {
        let dir = checkpoints
            .dir
            .ok_or_else(|| LearnError::Data("--resume needs a checkpoint directory".into()))?;
        state = checkpoint::load(dir, &shape, config, &provenance)?;
        net = checkpoint::weights_into(net, &state.weights)?;
    }
    let mut optim = AdamConfig::new().init();
    let ones = Tensor::<2>::ones([1, data.state.outputs], &train_device);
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
            let b = batch(data, &x, chunk, branches, &train_device);
            let loss = branched_l1_loss(
                &net.forward_all(b.images, b.state),
                &b.target,
                &b.masks,
                &ones,
            );
            let value = loss.clone().into_scalar::<f32>() as f64;
            if !value.is_finite() {
                return Err(LearnError::Diverged { epoch });
            }
            loss_sum += value;
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            let lr = learning_rate(config, epoch, batches, bi);
            net = optim.step(lr, net, grads);
            if bi % 16 == 0 || bi + 1 == batches {
                on_progress(Progress::Batch(
                    epoch,
                    bi + 1,
                    batches,
                    loss_sum / (bi + 1) as f64,
                ));
            }
        }
        let validation_l1 = validate(&net.valid(), data, &x, &val_rows, branches, device);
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
        let weights = checkpoint::weights_bytes(&net.valid())?;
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
    let network = checkpoint::weights_into(CameraNetwork::new(&shape, 0, device), &weights)?;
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
    net: &CameraNetwork,
    data: &CameraDataset,
    x: &[f32],
    rows: &[usize],
    branches: usize,
    device: &Device,
) -> Vec<f64> {
    let a = data.state.outputs;
    let mut sum = vec![0f64; branches];
    let mut count = vec![0usize; branches];
    for chunk in rows.chunks(256) {
        let b = batch(data, x, chunk, branches, device);
        let out: Vec<Vec<f32>> = net
            .forward_all(b.images, b.state)
            .into_iter()
            .map(|t| t.into_data().try_to_vec::<f32>().unwrap_or_default())
            .collect();
        for (k, &r) in chunk.iter().enumerate() {
            let br = data.state.branch[r] as usize;
            let pred = &out[br][k * a..(k + 1) * a];
            sum[br] += pred
                .iter()
                .zip(&data.state.y[r * a..(r + 1) * a])
                .map(|(p, t)| (p - t).abs() as f64)
                .sum::<f64>();
            count[br] += 1;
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
            &crate::default_device(),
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
        assert_eq!(checkpoint::weights_bytes(&t.network).unwrap(), t.weights);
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
                &crate::default_device(),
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
                    &crate::default_device(),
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
            train_camera(
                data,
                &heads(),
                layers,
                c,
                &crate::default_device(),
                checkpoints,
                |_| {},
            )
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
            &crate::default_device(),
            Checkpointing::default(),
            |_| {},
        )
        .unwrap_err();
        assert!(e.to_string().contains("images do not match"), "{e}");
    }
}

//! Throughput of training and inference, for `nearmiss bench learn`.

use crate::imitation::{train, Checkpointing, Dataset, Heads, TrainConfig};
use crate::inference::InferenceMlp;
use crate::network::{BranchedMlp, NetworkShape};
use burn::prelude::*;
use std::hint::black_box;
use std::time::Instant;

/// What was measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct LearnBench {
    /// Observation width used.
    pub inputs: usize,
    /// Training samples per second (Adam, batch 256, the default network): the trainer's
    /// whole epoch on the hand-written gradient, shuffling and validation included.
    pub train_samples_per_sec: f64,
    /// One Adam step at batch 256, microseconds (the same epoch).
    pub train_step_us: f64,
    /// The baseline measured in the same run: Adam steps of burn's autodiff on the same
    /// network and batches (how the trainer computed them before), samples per second.
    pub burn_train_samples_per_sec: f64,
    /// `train_samples_per_sec / burn_train_samples_per_sec`.
    pub train_speedup: f64,
    /// burn forward of a batch of 256, microseconds.
    pub burn_forward_256_us: f64,
    /// The hand-written forward of a batch of 256 (one sample at a time), microseconds.
    pub fast_forward_256_us: f64,
    /// The hand-written forward of one sample, microseconds.
    pub fast_forward_1_us: f64,
    /// The batched hand-written forward of a batch of 256 (branches alternating), microseconds.
    pub batched_forward_256_us: f64,
}

/// Measures on synthetic data of `inputs` features and two branches.
pub fn measure(inputs: usize, samples: usize) -> LearnBench {
    let mut ds = Dataset {
        inputs,
        outputs: 2,
        ..Default::default()
    };
    for i in 0..samples {
        for k in 0..inputs {
            ds.x.push(((i * 31 + k * 17) % 101) as f32 / 50.0 - 1.0);
        }
        ds.y.extend_from_slice(&[0.0, ((i % 7) as f32 - 3.0) * 0.5]);
        ds.branch.push((i % 2) as u8);
        ds.group.push((i / 100) as u64);
    }
    let config = TrainConfig {
        max_epochs: 1,
        samples_per_epoch: samples,
        validation_fraction: 0.05,
        ..Default::default()
    };
    let burn_train_samples_per_sec = burn_training(&ds, &config, samples.min(100_000));
    let heads = Heads {
        branches: 2,
        low: vec![-0.5, -3.5],
        high: vec![0.5, 2.0],
    };
    let start = Instant::now();
    let trained = train(&ds, &heads, &config, Checkpointing::default(), |_| {})
        .expect("synthetic data trains");
    let train_secs = start.elapsed().as_secs_f64();
    let train_samples_per_sec = trained.log[0].samples_per_sec;
    let steps = samples.div_ceil(config.batch_size) as f64;

    let shape = NetworkShape {
        inputs,
        trunk_hidden: config.trunk_hidden,
        branch_hidden: config.branch_hidden,
        branches: 2,
        output_low: heads.low.clone(),
        output_high: heads.high.clone(),
    };
    let device = crate::default_device();
    let net = BranchedMlp::new(&shape, 1, &device);
    let batch: Vec<f32> = ds.x[..256 * inputs].to_vec();
    let reps = 200;
    let t = Instant::now();
    for _ in 0..reps {
        let x = Tensor::<2>::from_data(TensorData::new(batch.clone(), [256, inputs]), &device);
        let out = net.forward_all(x);
        black_box(out[0].clone().into_data());
    }
    let burn_forward_256_us = t.elapsed().as_secs_f64() * 1e6 / reps as f64;
    let fast = InferenceMlp::from_network(&net, &shape);
    let mut out = [0f32; 2];
    let t = Instant::now();
    for _ in 0..reps {
        for r in 0..256 {
            fast.forward(&batch[r * inputs..(r + 1) * inputs], r % 2, &mut out);
            black_box(out);
        }
    }
    let fast_forward_256_us = t.elapsed().as_secs_f64() * 1e6 / reps as f64;
    let branch: Vec<usize> = (0..256).map(|r| r % 2).collect();
    let mut outs = vec![0f32; 256 * 2];
    let mut scratch = crate::inference::BatchScratch::default();
    fast.forward_batch(&batch, &branch, &mut outs, &mut scratch); // warm the scratch
    let reps = 2000;
    let t = Instant::now();
    for _ in 0..reps {
        fast.forward_batch(black_box(&batch), &branch, &mut outs, &mut scratch);
        black_box(&outs);
    }
    let batched_forward_256_us = t.elapsed().as_secs_f64() * 1e6 / reps as f64;
    LearnBench {
        inputs,
        train_samples_per_sec,
        train_step_us: train_secs * 1e6 / steps,
        burn_train_samples_per_sec,
        train_speedup: train_samples_per_sec / burn_train_samples_per_sec,
        burn_forward_256_us,
        fast_forward_256_us,
        fast_forward_1_us: fast_forward_256_us / 256.0,
        batched_forward_256_us,
    }
}

/// Adam steps of burn's autodiff on the default network over the first `samples` rows of
/// `ds` (two branches, batches of `config.batch_size`), samples per second.
fn burn_training(ds: &Dataset, config: &TrainConfig, samples: usize) -> f64 {
    use crate::network::branched_l1_loss;
    use burn::optim::{AdamConfig, GradientsParams};
    let (d, a, n) = (ds.inputs, ds.outputs, config.batch_size);
    let shape = NetworkShape {
        inputs: d,
        trunk_hidden: config.trunk_hidden,
        branch_hidden: config.branch_hidden,
        branches: 2,
        output_low: vec![-0.5, -3.5],
        output_high: vec![0.5, 2.0],
    };
    let device = crate::default_device().autodiff();
    let mut net = BranchedMlp::new(&shape, 1, &device);
    let mut optim = AdamConfig::new().init();
    let scale = Tensor::<2>::from_data(TensorData::new(vec![1.0f32; a], [1, a]), &device);
    let batches = (samples / n).max(1);
    let start = Instant::now();
    for k in 0..batches {
        let rows = (k * n..(k + 1) * n).map(|r| r % ds.len());
        let (mut bx, mut by, mut masks) = (Vec::new(), Vec::new(), vec![vec![0f32; n]; 2]);
        for (j, r) in rows.enumerate() {
            bx.extend_from_slice(&ds.x[r * d..(r + 1) * d]);
            by.extend_from_slice(&ds.y[r * a..(r + 1) * a]);
            masks[ds.branch[r] as usize][j] = 1.0;
        }
        let tm: Vec<(Tensor<2>, usize)> = masks
            .into_iter()
            .map(|m| {
                let c = m.iter().filter(|&&v| v > 0.0).count();
                (
                    Tensor::<2>::from_data(TensorData::new(m, [n, 1]), &device),
                    c,
                )
            })
            .collect();
        let tx = Tensor::<2>::from_data(TensorData::new(bx, [n, d]), &device);
        let ty = Tensor::<2>::from_data(TensorData::new(by, [n, a]), &device);
        let loss = branched_l1_loss(&net.forward_all(tx), &ty, &tm, &scale);
        black_box(loss.clone().into_scalar::<f32>());
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(config.learning_rate, net, grads);
    }
    (batches * n) as f64 / start.elapsed().as_secs_f64()
}

/// What was measured of a [`crate::camera_network::CameraNetwork`] on one device.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CameraNetworkBench {
    /// The device (`flex`, `ndarray`).
    pub device: String,
    /// One observation's features (batch 1), microseconds.
    pub features_1_us: f64,
    /// A batch of 256 observations' features and heads, microseconds.
    pub forward_256_us: f64,
    /// Adam steps on minibatches of 64, training samples per second.
    pub train_64_samples_per_sec: f64,
    /// Adam steps on minibatches of 256 (the camera trainer's default), samples per second.
    pub train_samples_per_sec: f64,
}

/// Microseconds per call of `f` over `reps` calls, after one warm-up call.
fn time_us(reps: usize, f: &mut dyn FnMut()) -> f64 {
    f();
    let t = Instant::now();
    for _ in 0..reps {
        f();
    }
    t.elapsed().as_secs_f64() * 1e6 / reps as f64
}

/// Measures the camera network of `shape` on `device` (random weights and images; the cost
/// does not depend on them).
pub fn camera_network(
    shape: &crate::camera_network::CameraShape,
    name: &str,
    device: &Device,
) -> CameraNetworkBench {
    use crate::camera_network::{image_batch, CameraNetwork};
    use crate::network::branched_l1_loss;
    use burn::optim::{AdamConfig, GradientsParams};
    let images = |n: usize, device: &Device| -> Vec<Tensor<4>> {
        shape
            .images
            .iter()
            .map(|im| {
                let bytes: Vec<u8> = (0..n * im.len()).map(|i| (i * 37 % 251) as u8).collect();
                image_batch(&bytes, *im, device)
            })
            .collect()
    };
    let state = |n: usize, device: &Device| {
        Tensor::<2>::from_data(
            TensorData::new(
                vec![0.25f32; n * shape.state_inputs],
                [n, shape.state_inputs],
            ),
            device,
        )
    };
    let net = CameraNetwork::new(shape, 1, device);
    let features_1_us = time_us(300, &mut || {
        let f = net.features(images(1, device), state(1, device));
        black_box(f.into_data());
    });
    let forward_256_us = time_us(5, &mut || {
        let out = net.forward_all(images(256, device), state(256, device));
        black_box(out[0].clone().into_data());
    });
    let train_device = device.clone().autodiff();
    let mut tnet = CameraNetwork::new(shape, 1, &train_device);
    let mut optim = AdamConfig::new().init();
    let a = shape.outputs();
    let ones = Tensor::<2>::ones([1, a], &train_device);
    // Microseconds of one Adam step on a minibatch of `n` (forward, L1 loss, backward, step).
    let mut train_step_us = |n: usize, reps: usize| {
        let target = Tensor::<2>::zeros([n, a], &train_device);
        let masks: Vec<(Tensor<2>, usize)> = (0..shape.branches)
            .map(|_| (Tensor::<2>::ones([n, 1], &train_device), n))
            .collect();
        time_us(reps, &mut || {
            let out = tnet.forward_all(images(n, &train_device), state(n, &train_device));
            let loss = branched_l1_loss(&out, &target, &masks, &ones);
            let grads = GradientsParams::from_grads(loss.backward(), &tnet);
            tnet = optim.step(1e-4, tnet.clone(), grads);
        })
    };
    let step_64_us = train_step_us(64, 10);
    let step_256_us = train_step_us(256, 3);
    CameraNetworkBench {
        device: name.into(),
        features_1_us,
        forward_256_us,
        train_64_samples_per_sec: 64.0 * 1e6 / step_64_us,
        train_samples_per_sec: 256.0 * 1e6 / step_256_us,
    }
}

/// [`camera_network`]'s measurements of the hand-written forward pass and gradient
/// ([`crate::camera_gradient`]) on the same shape, images and minibatch sizes, on the calling
/// rayon pool's threads (its halves of a minibatch run in parallel when there are two).
pub fn hand_written_camera_network(
    shape: &crate::camera_network::CameraShape,
    name: &str,
) -> CameraNetworkBench {
    use crate::adam::Adam;
    use crate::camera_gradient::{CameraBatch, CameraWorkspace, FlatCameraNetwork};
    let images = |n: usize| -> Vec<Vec<u8>> {
        shape
            .images
            .iter()
            .map(|im| (0..n * im.len()).map(|i| (i * 37 % 251) as u8).collect())
            .collect()
    };
    let state = |n: usize| vec![0.25f32; n * shape.state_inputs];
    let mut net = FlatCameraNetwork::new(shape, 1);
    let mut ws = CameraWorkspace::default();
    let (one, one_state) = (images(1), state(1));
    let one: Vec<&[u8]> = one.iter().map(Vec::as_slice).collect();
    let features_1_us = time_us(300, &mut || {
        black_box(net.features_one(&one, &one_state));
    });
    let (many, many_state) = (images(256), state(256));
    let many: Vec<&[u8]> = many.iter().map(Vec::as_slice).collect();
    let forward_256_us = time_us(5, &mut || {
        let f = net.features(&many, &many_state, 256, &mut ws);
        for b in 0..shape.branches {
            black_box(net.branch(b, &f, 256, &mut ws));
        }
    });
    let a = shape.outputs();
    let mut adam = Adam::new(net.params.len());
    let mut grad = Vec::new();
    let ones = vec![1f32; a];
    // Microseconds of one Adam step on a minibatch of `n` (forward, L1 loss, backward, step).
    let mut train_step_us = |n: usize, reps: usize| {
        let (ims, st) = (images(n), state(n));
        let ims: Vec<&[u8]> = ims.iter().map(Vec::as_slice).collect();
        let y = vec![0f32; n * a];
        // Every sample in the first branch, as `camera_network`'s masks put them.
        let mut starts = vec![n; shape.branches + 1];
        starts[0] = 0;
        let batch = CameraBatch {
            images: &ims,
            state: &st,
            y: &y,
            starts: &starts,
        };
        time_us(reps, &mut || {
            black_box(net.gradient(&batch, &ones, &mut ws, &mut grad));
            adam.step(&mut net.params, &grad, 1e-4);
        })
    };
    let step_64_us = train_step_us(64, 10);
    let step_256_us = train_step_us(256, 3);
    CameraNetworkBench {
        device: name.into(),
        features_1_us,
        forward_256_us,
        train_64_samples_per_sec: 64.0 * 1e6 / step_64_us,
        train_samples_per_sec: 256.0 * 1e6 / step_256_us,
    }
}

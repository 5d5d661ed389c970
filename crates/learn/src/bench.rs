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
    /// Training samples per second (Adam, batch 256, the default network).
    pub train_samples_per_sec: f64,
    /// One Adam step at batch 256, microseconds.
    pub train_step_us: f64,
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
    let heads = Heads {
        branches: 2,
        low: vec![-0.5, -3.5],
        high: vec![0.5, 2.0],
    };
    let start = Instant::now();
    let trained = train(
        &ds,
        &heads,
        &config,
        &crate::default_device(),
        Checkpointing::default(),
        |_| {},
    )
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
        burn_forward_256_us,
        fast_forward_256_us,
        fast_forward_1_us: fast_forward_256_us / 256.0,
        batched_forward_256_us,
    }
}

//! The branched CoIL network (Codevilla et al. 2018, as in the H-ReIL paper): a shared feature
//! extractor with one fully connected hidden layer, then per mode one more hidden layer that
//! outputs the controls, squashed into the action bounds. With one branch it is the plain IL
//! baseline ("the same architecture without branching").

use burn::module::Param;
use burn::nn::{Linear, Relu};
use burn::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The sizes and output bounds of a [`BranchedMlp`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NetworkShape {
    /// Input length (normalised observation).
    pub inputs: usize,
    /// Width of the shared hidden layer.
    pub trunk_hidden: usize,
    /// Width of each branch's hidden layer.
    pub branch_hidden: usize,
    /// Number of branches (modes); 1 for the plain IL baseline.
    pub branches: usize,
    /// Lower bound of each output (action component).
    pub output_low: Vec<f32>,
    /// Upper bound of each output.
    pub output_high: Vec<f32>,
}

impl NetworkShape {
    /// Number of outputs.
    pub fn outputs(&self) -> usize {
        self.output_low.len()
    }
}

/// One branch: hidden layer, then the output layer.
#[derive(Module, Debug)]
pub struct Branch {
    /// Hidden layer.
    pub hidden: Linear,
    /// Output layer (pre-squash).
    pub output: Linear,
}

/// Shared trunk + one branch per mode.
#[derive(Module, Debug)]
pub struct BranchedMlp {
    /// The shared feature extractor.
    pub trunk: Linear,
    /// One branch per mode.
    pub branches: Vec<Branch>,
    activation: Relu,
    low: Tensor<2>,
    span: Tensor<2>,
}

impl BranchedMlp {
    /// A freshly initialised network on `device`; the weights are drawn from a generator seeded
    /// with `seed` (not burn's global one), so initialisation is reproducible whatever else runs.
    pub fn new(shape: &NetworkShape, seed: u64, device: &Device) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut linear = |i, o| seeded_linear(i, o, &mut rng, device);
        let trunk = linear(shape.inputs, shape.trunk_hidden);
        let branches = (0..shape.branches)
            .map(|_| Branch {
                hidden: linear(shape.trunk_hidden, shape.branch_hidden),
                output: linear(shape.branch_hidden, shape.outputs()),
            })
            .collect();
        let a = shape.outputs();
        let row = |v: &[f32]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, a]), device);
        let (low, high) = (row(&shape.output_low), row(&shape.output_high));
        Self {
            trunk,
            branches,
            activation: Relu::new(),
            span: high - low.clone(),
            low,
        }
    }

    /// Every branch's squashed output for a batch `[batch, inputs]`: `branches × [batch, outputs]`.
    pub fn forward_all(&self, x: Tensor<2>) -> Vec<Tensor<2>> {
        let features = self.activation.forward(self.trunk.forward(x));
        self.branches
            .iter()
            .map(|b| {
                let h = self.activation.forward(b.hidden.forward(features.clone()));
                let z = b.output.forward(h);
                // a = low + (tanh z + 1) / 2 · (high − low)
                self.low.clone() + (z.tanh() + 1.0) * 0.5 * self.span.clone()
            })
            .collect()
    }
}

/// A dense layer with burn's default initialisation, U(−k, k) with k = √(1 / inputs), drawn
/// from `rng`.
pub(crate) fn seeded_linear(
    inputs: usize,
    outputs: usize,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Linear {
    let k = (1.0 / inputs.max(1) as f32).sqrt();
    let mut draw = |n: usize| -> Vec<f32> {
        (0..n)
            .map(|_| k * (2.0 * rng.random::<f32>() - 1.0))
            .collect()
    };
    let w = draw(inputs * outputs);
    let b = draw(outputs);
    Linear {
        weight: Param::from_tensor(Tensor::<2>::from_data(
            TensorData::new(w, [inputs, outputs]),
            device,
        )),
        bias: Some(Param::from_tensor(Tensor::<1>::from_data(
            TensorData::new(b, [outputs]),
            device,
        ))),
    }
}

/// Eq. (1) of the paper: the mean over modes of the mean L1 distance between expert and
/// predicted actions. `masks[i]` is `([batch, 1]` with 1 where the sample belongs to mode `i`,
/// the number of such samples`)`; modes absent from the batch are left out of the mean.
/// `scale` (`[1, outputs]`) weighs each output's absolute error (ones: Eq. (1) as written).
/// Returns a one-element tensor.
pub fn branched_l1_loss(
    predictions: &[Tensor<2>],
    target: &Tensor<2>,
    masks: &[(Tensor<2>, usize)],
    scale: &Tensor<2>,
) -> Tensor<1> {
    let present: Vec<_> = predictions
        .iter()
        .zip(masks)
        .filter(|(_, (_, n))| *n > 0)
        .collect();
    let mut total = Tensor::<1>::zeros([1], &target.device());
    for &(pred, (mask, n)) in &present {
        let l1 = ((pred.clone() - target.clone()).abs() * scale.clone()).sum_dim(1) * mask.clone();
        total = total + l1.sum() / *n as f32;
    }
    total / present.len().max(1) as f32
}

//! The branched CoIL network ([`BranchedMlp`]) as one flat parameter vector with a
//! hand-written gradient of Eq. (1)'s loss, for the imitation trainer.
//!
//! Why not burn's autodiff: the network is one 128-unit shared layer and a 64-unit layer per
//! branch, a minibatch 256 rows. burn trained about 180,000 samples a second on one core
//! (a quick-preset study spent two thirds of its time there); its per-operation dispatch and
//! graph cost more than the products, and it ran every branch on every sample and masked the
//! others away. Here a minibatch is sorted by branch, each branch runs only on its own rows,
//! and the forward and backward pass are a dozen [`crate::dense`] products. `nearmiss bench
//! learn` measures both on the same batches; the tests check the gradient against burn's
//! autodiff of [`crate::network::branched_l1_loss`] and Adam's steps against burn's Adam.

use crate::dense::{self, LayerSlot};
use crate::inference::{Dense, InferenceMlp};
use crate::network::{BranchedMlp, NetworkShape};
use crate::ppo::Activation;
use burn::module::Param;
use burn::prelude::*;

/// A [`BranchedMlp`]'s weights, laid out trunk, then per branch its hidden and output layer
/// (weights row-major `inputs × outputs`, burn's layout, then biases).
#[derive(Clone, Debug, PartialEq)]
pub struct FlatBranchedMlp {
    /// Every weight and bias.
    pub params: Vec<f32>,
    /// The shared layer.
    pub trunk: LayerSlot,
    /// Per branch: hidden layer, output layer.
    pub branches: Vec<[LayerSlot; 2]>,
    /// The shape and output bounds.
    pub shape: NetworkShape,
}

/// One minibatch, its rows sorted by branch: rows `starts[b]..starts[b + 1]` are branch `b`'s.
#[derive(Clone, Copy, Debug)]
pub struct SortedBatch<'a> {
    /// Normalised inputs, `rows × inputs`.
    pub x: &'a [f32],
    /// Targets, `rows × outputs`.
    pub y: &'a [f32],
    /// Where each branch's rows start (`branches + 1` entries, the last the row count).
    pub starts: &'a [usize],
}

/// Scratch of the forward and backward pass (kept between minibatches).
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    trunk: Vec<f32>,
    d_trunk: Vec<f32>,
    heads: HeadScratch,
}

/// Scratch of the branches' share of the pass ([`branches_gradient`]).
#[derive(Clone, Debug, Default)]
pub struct HeadScratch {
    hidden: Vec<f32>,
    out: Vec<f32>,
    d_out: Vec<f32>,
    d_hidden: Vec<f32>,
}

impl FlatBranchedMlp {
    /// The weights of `net`.
    pub fn from_network(net: &BranchedMlp, shape: &NetworkShape) -> Self {
        let fast = InferenceMlp::from_network(net, shape);
        let mut params = Vec::new();
        let mut push = |d: &Dense| {
            let weight = params.len();
            params.extend_from_slice(&d.weight);
            let bias = params.len();
            params.extend_from_slice(&d.bias);
            LayerSlot {
                inputs: d.inputs,
                outputs: d.outputs,
                weight,
                bias,
            }
        };
        let trunk = push(&fast.trunk);
        let branches = fast
            .branches
            .iter()
            .map(|(h, o)| [push(h), push(o)])
            .collect();
        Self {
            params,
            trunk,
            branches,
            shape: shape.clone(),
        }
    }

    fn dense(&self, slot: &LayerSlot) -> Dense {
        let (w, b) = slot.split(&self.params);
        Dense::new(slot.inputs, slot.outputs, w.to_vec(), b.to_vec())
    }

    /// The hand-written forward pass over these weights.
    pub fn inference(&self) -> InferenceMlp {
        InferenceMlp {
            shape: self.shape.clone(),
            trunk: self.dense(&self.trunk),
            branches: self
                .branches
                .iter()
                .map(|[h, o]| (self.dense(h), self.dense(o)))
                .collect(),
        }
    }

    /// A burn network with these weights on `device` (for the safetensors file).
    pub fn to_network(&self, device: &Device) -> BranchedMlp {
        let mut net = BranchedMlp::new(&self.shape, 0, device);
        let set = |l: &mut burn::nn::Linear, slot: &LayerSlot| {
            let (w, b) = slot.split(&self.params);
            l.weight = Param::from_tensor(Tensor::<2>::from_data(
                TensorData::new(w.to_vec(), [slot.inputs, slot.outputs]),
                device,
            ));
            l.bias = Some(Param::from_tensor(Tensor::<1>::from_data(
                TensorData::new(b.to_vec(), [slot.outputs]),
                device,
            )));
        };
        set(&mut net.trunk, &self.trunk);
        for (b, [h, o]) in net.branches.iter_mut().zip(&self.branches) {
            set(&mut b.hidden, h);
            set(&mut b.output, o);
        }
        net
    }

    /// Eq. (1)'s loss on `batch` — the mean over the branches present of each one's mean
    /// weighted L1 error (`weights` per output) — and its gradient, written into `grad`.
    pub fn gradient(
        &self,
        batch: &SortedBatch<'_>,
        weights: &[f32],
        ws: &mut Workspace,
        grad: &mut Vec<f32>,
    ) -> f64 {
        let relu = Activation::Relu;
        let (p, t) = (&self.params, &self.trunk);
        let n = *batch.starts.last().unwrap_or(&0);
        grad.clear();
        grad.resize(p.len(), 0.0);
        if n == 0 {
            return 0.0;
        }
        dense::forward(t, p, batch.x, n, &mut ws.trunk, Some(relu));
        ws.d_trunk.clear();
        ws.d_trunk.resize(n * t.outputs, 0.0);
        let heads = Heads {
            branches: &self.branches,
            low: &self.shape.output_low,
            high: &self.shape.output_high,
        };
        let features = Features {
            values: &ws.trunk,
            width: t.outputs,
        };
        let loss = heads.gradient(
            p,
            features,
            batch,
            weights,
            &mut ws.heads,
            grad,
            &mut ws.d_trunk,
        );
        dense::backward(t, p, batch.x, n, &ws.d_trunk, grad, None, relu);
        loss
    }
}

/// The branches of a flat network: per branch its hidden and output layer, and the bounds
/// the outputs are squashed into.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Heads<'a> {
    pub branches: &'a [[LayerSlot; 2]],
    pub low: &'a [f32],
    pub high: &'a [f32],
}

/// What the branches read: `rows × width` values (after their ReLU), rows sorted by branch.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Features<'a> {
    pub values: &'a [f32],
    pub width: usize,
}

impl Heads<'_> {
    /// The branches' share of Eq. (1) on `features` (rows sorted as `batch.starts` says; the
    /// batch's `x` is not read): the loss; the branches' gradient, added to `grad`; and in
    /// `d_features` the gradient with respect to the features before their ReLU, which is
    /// where the layers under them continue the backward pass.
    #[allow(clippy::too_many_arguments)]
    pub fn gradient(
        &self,
        p: &[f32],
        features: Features<'_>,
        batch: &SortedBatch<'_>,
        weights: &[f32],
        ws: &mut HeadScratch,
        grad: &mut [f32],
        d_features: &mut [f32],
    ) -> f64 {
        let relu = Activation::Relu;
        let (h, a) = (features.width, self.low.len());
        let present = batch.starts.windows(2).filter(|w| w[1] > w[0]).count();
        let mut loss = 0.0;
        for (b, [hidden, output]) in self.branches.iter().enumerate() {
            let (s, e) = (batch.starts[b], batch.starts[b + 1]);
            let rows = e - s;
            if rows == 0 {
                continue;
            }
            let features = &features.values[s * h..e * h];
            dense::forward(hidden, p, features, rows, &mut ws.hidden, Some(relu));
            dense::forward(output, p, &ws.hidden, rows, &mut ws.out, None);
            // a = low + (tanh z + 1)/2 · span; d|a − y|/dz = sign(a − y) · span/2 · (1 − tanh²).
            let coef = 1.0 / (present * rows) as f32;
            ws.d_out.clear();
            ws.d_out.resize(rows * a, 0.0);
            let mut sum = 0.0f64;
            for (j, (z, dz)) in ws
                .out
                .chunks_exact(a)
                .zip(ws.d_out.chunks_exact_mut(a))
                .enumerate()
            {
                let y = &batch.y[(s + j) * a..(s + j + 1) * a];
                for k in 0..a {
                    let (lo, hi) = (self.low[k], self.high[k]);
                    let th = z[k].tanh();
                    let err = lo + (th + 1.0) * 0.5 * (hi - lo) - y[k];
                    sum += (weights[k] * err.abs()) as f64;
                    // burn's |x|′ at 0 is 0, as here; `signum` would give 1.
                    let sign = if err > 0.0 {
                        1.0
                    } else if err < 0.0 {
                        -1.0
                    } else {
                        0.0
                    };
                    dz[k] = coef * weights[k] * sign * 0.5 * (hi - lo) * (1.0 - th * th);
                }
            }
            loss += sum * coef as f64;
            ws.d_hidden.clear();
            ws.d_hidden.resize(rows * hidden.outputs, 0.0);
            let d_hidden = Some((&mut ws.d_hidden[..], &ws.hidden[..]));
            dense::backward(output, p, &ws.hidden, rows, &ws.d_out, grad, d_hidden, relu);
            let d_features = Some((&mut d_features[s * h..e * h], features));
            dense::backward(
                hidden,
                p,
                features,
                rows,
                &ws.d_hidden,
                grad,
                d_features,
                relu,
            );
        }
        loss
    }

    /// Branch `b`'s squashed outputs (`rows × outputs`, into `out`) on `rows` rows of
    /// `features`; `hidden` is scratch.
    pub fn forward(
        &self,
        p: &[f32],
        b: usize,
        features: &[f32],
        rows: usize,
        hidden: &mut Vec<f32>,
        out: &mut Vec<f32>,
    ) {
        let [h, o] = &self.branches[b];
        dense::forward(h, p, features, rows, hidden, Some(Activation::Relu));
        dense::forward(o, p, hidden, rows, out, None);
        let a = self.low.len();
        for row in out.chunks_exact_mut(a) {
            for (k, z) in row.iter_mut().enumerate() {
                *z = self.low[k] + (z.tanh() + 1.0) * 0.5 * (self.high[k] - self.low[k]);
            }
        }
    }
}

/// The rows of `chunk` in order of their `branch` (stable within a branch) into `order`;
/// `starts` receives each branch's first position (`branches + 1` entries).
pub fn branch_order(
    chunk: &[usize],
    branch: &[u8],
    branches: usize,
    order: &mut Vec<usize>,
    starts: &mut Vec<usize>,
) {
    starts.clear();
    starts.resize(branches + 1, 0);
    for &r in chunk {
        starts[branch[r] as usize + 1] += 1;
    }
    for b in 0..branches {
        starts[b + 1] += starts[b];
    }
    let mut next: Vec<usize> = starts[..branches].to_vec();
    order.clear();
    order.resize(chunk.len(), 0);
    for &r in chunk {
        let k = &mut next[branch[r] as usize];
        order[*k] = r;
        *k += 1;
    }
}

/// Gathers `chunk`'s rows of `x` (`d` wide) and `y` (`a` wide) into `bx`, `by`, sorted by
/// `branch` (stable within a branch); `starts` receives each branch's first row.
#[allow(clippy::too_many_arguments)]
pub fn sort_batch(
    chunk: &[usize],
    x: &[f32],
    y: &[f32],
    branch: &[u8],
    (d, a, branches): (usize, usize, usize),
    bx: &mut Vec<f32>,
    by: &mut Vec<f32>,
    starts: &mut Vec<usize>,
) {
    let mut order = Vec::new();
    branch_order(chunk, branch, branches, &mut order, starts);
    bx.resize(chunk.len() * d, 0.0);
    by.resize(chunk.len() * a, 0.0);
    for (k, &r) in order.iter().enumerate() {
        bx[k * d..(k + 1) * d].copy_from_slice(&x[r * d..(r + 1) * d]);
        by[k * a..(k + 1) * a].copy_from_slice(&y[r * a..(r + 1) * a]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adam::Adam;
    use crate::network::branched_l1_loss;
    use burn::optim::{AdamConfig, GradientsParams};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn shape(branches: usize) -> NetworkShape {
        NetworkShape {
            inputs: 5,
            trunk_hidden: 12,
            branch_hidden: 7,
            branches,
            output_low: vec![-0.5, -3.5],
            output_high: vec![0.5, 2.0],
        }
    }

    /// A batch of `m` rows in random branches (branch `absent` never drawn), unsorted.
    fn batch(
        m: usize,
        branches: usize,
        absent: Option<u8>,
        seed: u64,
    ) -> (Vec<f32>, Vec<f32>, Vec<u8>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let x = (0..m * 5).map(|_| rng.random_range(-2.0..2.0)).collect();
        let y = (0..m)
            .flat_map(|_| [rng.random_range(-0.5..0.5), rng.random_range(-3.5..2.0)])
            .collect();
        let branch = (0..m)
            .map(|_| loop {
                let b = rng.random_range(0..branches as u8);
                if Some(b) != absent {
                    break b;
                }
            })
            .collect();
        (x, y, branch)
    }

    /// burn's Eq. (1) loss of `net` on the unsorted batch (how the trainer computed it before).
    fn burn_loss(
        net: &BranchedMlp,
        (x, y, branch): &(Vec<f32>, Vec<f32>, Vec<u8>),
        weights: &[f32],
        device: &Device,
    ) -> Tensor<1> {
        let (m, branches) = (branch.len(), net.branches.len());
        let tx = Tensor::<2>::from_data(TensorData::new(x.clone(), [m, 5]), device);
        let ty = Tensor::<2>::from_data(TensorData::new(y.clone(), [m, 2]), device);
        let masks: Vec<(Tensor<2>, usize)> = (0..branches as u8)
            .map(|b| {
                let mask: Vec<f32> = branch.iter().map(|&r| f32::from(r == b)).collect();
                let n = branch.iter().filter(|&&r| r == b).count();
                (
                    Tensor::<2>::from_data(TensorData::new(mask, [m, 1]), device),
                    n,
                )
            })
            .collect();
        let scale = Tensor::<2>::from_data(TensorData::new(weights.to_vec(), [1, 2]), device);
        branched_l1_loss(&net.forward_all(tx), &ty, &masks, &scale)
    }

    /// burn's loss and autodiff gradient of `net` on the unsorted batch, in the flat layout.
    fn burn_gradient(
        net: &BranchedMlp,
        flat: &FlatBranchedMlp,
        data: &(Vec<f32>, Vec<f32>, Vec<u8>),
        weights: &[f32],
        device: &Device,
    ) -> (f64, Vec<f32>) {
        let loss = burn_loss(net, data, weights, device);
        let value = loss.clone().into_scalar::<f32>() as f64;
        let grads = loss.backward();
        let mut out = vec![0f32; flat.params.len()];
        let mut put = |l: &burn::nn::Linear, slot: &LayerSlot| {
            let g = |t: Option<Tensor<2>>| t.map(|t| t.into_data().try_to_vec::<f32>().unwrap());
            if let Some(w) = g(l.weight.val().grad(&grads)) {
                out[slot.weight..slot.weight + w.len()].copy_from_slice(&w);
            }
            let b = l.bias.as_ref().unwrap().val().grad(&grads);
            if let Some(b) = b.map(|t| t.into_data().try_to_vec::<f32>().unwrap()) {
                out[slot.bias..slot.bias + b.len()].copy_from_slice(&b);
            }
        };
        put(&net.trunk, &flat.trunk);
        for (b, [h, o]) in net.branches.iter().zip(&flat.branches) {
            put(&b.hidden, h);
            put(&b.output, o);
        }
        (value, out)
    }

    fn sorted(
        (x, y, branch): &(Vec<f32>, Vec<f32>, Vec<u8>),
        branches: usize,
    ) -> (Vec<f32>, Vec<f32>, Vec<usize>) {
        let rows: Vec<usize> = (0..branch.len()).collect();
        let (mut bx, mut by, mut starts) = (Vec::new(), Vec::new(), Vec::new());
        sort_batch(
            &rows,
            x,
            y,
            branch,
            (5, 2, branches),
            &mut bx,
            &mut by,
            &mut starts,
        );
        (bx, by, starts)
    }

    /// The hand-written loss and gradient agree with burn's autodiff: two and three branches,
    /// one branch absent from the batch, the plain network, equal and unequal output weights,
    /// weights large enough that the tanh saturates on some rows.
    #[test]
    fn gradient_agrees_with_burn_autodiff() {
        let device = crate::default_device().autodiff();
        for (branches, absent, weights) in [
            (2, None, [1.0, 1.0]),
            (3, Some(1), [2.0, 0.36]),
            (1, None, [1.0, 1.0]),
        ] {
            let s = shape(branches);
            let net = BranchedMlp::new(&s, 11, &device);
            let mut flat = FlatBranchedMlp::from_network(&net, &s);
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            flat.params
                .iter_mut()
                .for_each(|p| *p += rng.random_range(-0.4..0.4));
            let net = flat.to_network(&device);
            let data = batch(41, branches, absent, 3);
            let (want_loss, want) = burn_gradient(&net, &flat, &data, &weights, &device);
            let (bx, by, starts) = sorted(&data, branches);
            let b = SortedBatch {
                x: &bx,
                y: &by,
                starts: &starts,
            };
            let mut grad = Vec::new();
            let loss = flat.gradient(&b, &weights, &mut Workspace::default(), &mut grad);
            assert!((loss - want_loss).abs() < 1e-5, "{loss} vs {want_loss}");
            assert!(grad.iter().any(|g| g.abs() > 1e-3));
            for (i, (g, w)) in grad.iter().zip(&want).enumerate() {
                assert!(
                    (g - w).abs() < 1e-5 + 1e-3 * w.abs(),
                    "{branches} branches: parameter {i}: {g} vs {w}"
                );
            }
        }
    }

    /// Ten Adam steps here end where ten steps of burn's `AdamConfig::new()` on burn's
    /// autodiff gradient end, from the same weights on the same batches.
    #[test]
    fn adam_steps_follow_burns() {
        let device = crate::default_device().autodiff();
        let s = shape(2);
        let mut net = BranchedMlp::new(&s, 4, &device);
        let mut flat = FlatBranchedMlp::from_network(&net, &s);
        let mut optim = AdamConfig::new().init();
        let mut adam = Adam::new(flat.params.len());
        let (mut ws, mut grad) = (Workspace::default(), Vec::new());
        let weights = [1.0, 1.0];
        for step in 0..10 {
            let data = batch(64, 2, None, 100 + step);
            let loss = burn_loss(&net, &data, &weights, &device);
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            net = optim.step(3e-3, net, grads);

            let (bx, by, starts) = sorted(&data, 2);
            let b = SortedBatch {
                x: &bx,
                y: &by,
                starts: &starts,
            };
            flat.gradient(&b, &weights, &mut ws, &mut grad);
            adam.step(&mut flat.params, &grad, 3e-3);
        }
        let burn = FlatBranchedMlp::from_network(&net, &s);
        let moved = flat
            .params
            .iter()
            .zip(&FlatBranchedMlp::from_network(&BranchedMlp::new(&s, 4, &device), &s).params)
            .filter(|(a, b)| (*a - *b).abs() > 1e-3)
            .count();
        assert!(moved > flat.params.len() / 2, "{moved} parameters moved");
        for (i, (p, q)) in flat.params.iter().zip(&burn.params).enumerate() {
            assert!((p - q).abs() < 1e-4, "parameter {i}: {p} vs burn's {q}");
        }
    }

    /// The weights survive the round trip through burn's network and the inference copy
    /// computes what burn's forward does.
    #[test]
    fn round_trips_through_burn() {
        let device = crate::default_device();
        let s = shape(3);
        let net = BranchedMlp::new(&s, 9, &device);
        let flat = FlatBranchedMlp::from_network(&net, &s);
        let again = FlatBranchedMlp::from_network(&flat.to_network(&device), &s);
        assert_eq!(flat, again);
        let (x, _, _) = batch(4, 3, None, 1);
        let burn = net.forward_all(Tensor::<2>::from_data(
            TensorData::new(x.clone(), [4, 5]),
            &device,
        ));
        let fast = flat.inference();
        for (b, out) in burn.iter().enumerate() {
            let want = out.clone().into_data().try_to_vec::<f32>().unwrap();
            for r in 0..4 {
                let mut got = [0f32; 2];
                fast.forward(&x[r * 5..(r + 1) * 5], b, &mut got);
                for k in 0..2 {
                    assert!((got[k] - want[r * 2 + k]).abs() < 1e-5);
                }
            }
        }
    }

    #[test]
    fn sorting_groups_rows_by_branch_in_order() {
        let x: Vec<f32> = (0..6).map(|i| i as f32).collect();
        let y: Vec<f32> = (0..6).map(|i| 10.0 + i as f32).collect();
        let branch = [1u8, 0, 2, 1, 0, 1];
        let (mut bx, mut by, mut starts) = (Vec::new(), Vec::new(), Vec::new());
        sort_batch(
            &[5, 0, 1, 3, 4],
            &x,
            &y,
            &branch,
            (1, 1, 3),
            &mut bx,
            &mut by,
            &mut starts,
        );
        assert_eq!(starts, vec![0, 2, 5, 5]);
        assert_eq!(bx, vec![1.0, 4.0, 5.0, 0.0, 3.0]);
        assert_eq!(by, vec![11.0, 14.0, 15.0, 10.0, 13.0]);
    }
}

//! PPO's actor and critic as one flat parameter vector with hand-written gradients, Adam and
//! CleanRL's global gradient-norm clipping.
//!
//! Why not burn here: the networks are two 64-unit hidden layers and a minibatch is a few
//! hundred rows. At that size burn's per-operation dispatch, autodiff graph, allocations and
//! thread hand-offs were most of PPO's update time (profile of `nearmiss bench ppo`: its matrix
//! kernel 12 %, scheduler and thread wake-ups about 25 %). Here a minibatch's forward and
//! backward pass are a dozen matrix products ([`crate::dense`]) and the loss gradient is
//! written out. The tests check the gradient
//! against burn's autodiff of the same loss.
//!
//! A minibatch is always cut into [`SHARDS`] fixed halves whose gradients are summed in a fixed
//! order, so the result is the same whatever the number of threads.

pub use crate::adam::Adam;
use crate::dense;
pub use crate::dense::LayerSlot;
use crate::ppo::Activation;
use nearmiss_parallel::SpinPool;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Parts a minibatch is cut into for the gradient (run in parallel, summed in order).
pub const SHARDS: usize = 2;

/// The actor (observation → action logits) and the critic (observation → value), each with two
/// hidden layers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActorCritic {
    /// Every weight and bias, laid out as the slots say.
    pub params: Vec<f32>,
    /// The actor's three layers.
    pub actor: [LayerSlot; 3],
    /// The critic's three layers.
    pub critic: [LayerSlot; 3],
    /// Hidden activation.
    pub activation: Activation,
}

/// One minibatch, row `r` of every field describing the same sample.
#[derive(Clone, Copy, Debug)]
pub struct Minibatch<'a> {
    /// Normalised observations, `rows × inputs`.
    pub obs: &'a [f32],
    /// Actions taken.
    pub actions: &'a [usize],
    /// Their log-probabilities under the rollout policy.
    pub old_logprob: &'a [f32],
    /// Advantages (already normalised if that is wanted).
    pub advantages: &'a [f32],
    /// Return targets of the value function.
    pub returns: &'a [f32],
    /// Values under the rollout critic.
    pub old_values: &'a [f32],
}

impl Minibatch<'_> {
    /// Number of samples.
    pub fn rows(&self) -> usize {
        self.actions.len()
    }
}

/// The coefficients of PPO's loss.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossCoefficients {
    /// Surrogate (and value) clipping range.
    pub clip: f32,
    /// Clip the value loss around the old values.
    pub clip_value: bool,
    /// Entropy bonus.
    pub entropy: f32,
    /// Value-loss weight.
    pub value: f32,
}

/// The loss of a minibatch and the statistics PPO logs, as means over its samples.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LossTerms {
    /// Clipped surrogate loss.
    pub policy: f64,
    /// Value loss (with CleanRL's ½).
    pub value: f64,
    /// Mean policy entropy, nats.
    pub entropy: f64,
    /// policy − entropy·c_e + value·c_v.
    pub total: f64,
    /// Approximate KL (k3 estimator).
    pub approx_kl: f64,
    /// Fraction of samples whose ratio is outside the clipping range.
    pub clip_fraction: f64,
}

impl LossTerms {
    fn add(&mut self, o: &LossTerms) {
        self.policy += o.policy;
        self.value += o.value;
        self.entropy += o.entropy;
        self.total += o.total;
        self.approx_kl += o.approx_kl;
        self.clip_fraction += o.clip_fraction;
    }
}

/// Scratch of one shard's forward and backward pass (kept between minibatches).
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    actor_hidden: [Vec<f32>; 2],
    critic_hidden: [Vec<f32>; 2],
    logits: Vec<f32>,
    values: Vec<f32>,
    d_out: Vec<f32>,
    d_hidden: [Vec<f32>; 2],
    grad: Vec<f32>,
}

impl ActorCritic {
    /// Fresh networks with CleanRL's orthogonal initialisation (gain √2 for hidden layers,
    /// 0.01 for the actor's output, 1 for the critic's; zero biases), drawn from `seed`.
    pub fn new(
        inputs: usize,
        hidden: usize,
        actions: usize,
        activation: Activation,
        seed: u64,
    ) -> Self {
        use rand::SeedableRng;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut params = Vec::new();
        let mut layer = |i: usize, o: usize, gain: f64, rng: &mut ChaCha8Rng| {
            let weight = params.len();
            params.extend(orthogonal(i, o, gain, rng));
            let bias = params.len();
            params.extend(std::iter::repeat_n(0.0, o));
            LayerSlot {
                inputs: i,
                outputs: o,
                weight,
                bias,
            }
        };
        let s2 = std::f64::consts::SQRT_2;
        let actor = [
            layer(inputs, hidden, s2, &mut rng),
            layer(hidden, hidden, s2, &mut rng),
            layer(hidden, actions, 0.01, &mut rng),
        ];
        let critic = [
            layer(inputs, hidden, s2, &mut rng),
            layer(hidden, hidden, s2, &mut rng),
            layer(hidden, 1, 1.0, &mut rng),
        ];
        Self {
            params,
            actor,
            critic,
            activation,
        }
    }

    /// Observation length.
    pub fn inputs(&self) -> usize {
        self.actor[0].inputs
    }

    /// Number of actions.
    pub fn actions(&self) -> usize {
        self.actor[2].outputs
    }

    /// Whether the slots tile the parameter vector and chain together (for loaded files).
    pub fn is_consistent(&self) -> bool {
        let mut next = 0;
        let chains =
            |l: &[LayerSlot; 3]| l[0].outputs == l[1].inputs && l[1].outputs == l[2].inputs;
        for s in self.actor.iter().chain(&self.critic) {
            if s.weight != next || s.bias != next + s.inputs * s.outputs {
                return false;
            }
            next = s.bias + s.outputs;
        }
        next == self.params.len()
            && chains(&self.actor)
            && chains(&self.critic)
            && self.actor[0].inputs == self.critic[0].inputs
            && self.critic[2].outputs == 1
            && self.params.iter().all(|p| p.is_finite())
    }

    /// The logits (`rows × actions`) and values (`rows`) of `rows` normalised observations.
    pub fn evaluate(
        &self,
        x: &[f32],
        rows: usize,
        ws: &mut Workspace,
        logits: &mut Vec<f32>,
        values: &mut Vec<f32>,
    ) {
        self.forward(&self.actor, x, rows, &mut ws.actor_hidden, logits);
        self.forward(&self.critic, x, rows, &mut ws.critic_hidden, values);
    }

    /// The value of one normalised observation.
    pub fn value(&self, x: &[f32], ws: &mut Workspace) -> f32 {
        let mut out = std::mem::take(&mut ws.values);
        self.forward(&self.critic, x, 1, &mut ws.critic_hidden, &mut out);
        let v = out[0];
        ws.values = out;
        v
    }

    /// `rows` rows of `x` through `layers`: the hidden activations into `hidden`, the outputs
    /// into `out`.
    fn forward(
        &self,
        layers: &[LayerSlot; 3],
        x: &[f32],
        rows: usize,
        hidden: &mut [Vec<f32>; 2],
        out: &mut Vec<f32>,
    ) {
        let [h0, h1] = hidden;
        let (p, act) = (&self.params, Some(self.activation));
        dense::forward(&layers[0], p, x, rows, h0, act);
        dense::forward(&layers[1], p, h0, rows, h1, act);
        dense::forward(&layers[2], p, h1, rows, out, None);
    }

    /// Backpropagates `d_out` (`rows × outputs`) through `layers`, adding the parameter
    /// gradients into `grad`; `d_hidden` receives the gradients of the hidden activations'
    /// inputs.
    #[allow(clippy::too_many_arguments)]
    fn backward(
        &self,
        layers: &[LayerSlot; 3],
        x: &[f32],
        rows: usize,
        hidden: &[Vec<f32>; 2],
        d_out: &[f32],
        d_hidden: &mut [Vec<f32>; 2],
        grad: &mut [f32],
    ) {
        let [d0, d1] = d_hidden;
        let (p, act) = (&self.params, self.activation);
        d1.resize(rows * layers[2].inputs, 0.0);
        d0.resize(rows * layers[1].inputs, 0.0);
        let (h0, h1) = (&hidden[0], &hidden[1]);
        dense::backward(&layers[2], p, h1, rows, d_out, grad, Some((d1, h1)), act);
        dense::backward(&layers[1], p, h0, rows, d1, grad, Some((d0, h0)), act);
        dense::backward(&layers[0], p, x, rows, d0, grad, None, act);
    }

    /// PPO's loss on the rows `rows` of `mb`, as sums divided by `total_rows` (so that the
    /// shards of a minibatch add up to its means), its gradient added into `ws.grad`.
    fn shard_gradient(
        &self,
        mb: &Minibatch<'_>,
        rows: std::ops::Range<usize>,
        total_rows: usize,
        c: &LossCoefficients,
        ws: &mut Workspace,
    ) -> LossTerms {
        let (d, na, m) = (self.inputs(), self.actions(), rows.len());
        let scale = 1.0 / total_rows as f32;
        let x = &mb.obs[rows.start * d..rows.end * d];
        ws.grad.clear();
        ws.grad.resize(self.params.len(), 0.0);
        let mut terms = LossTerms::default();
        if m == 0 {
            return terms;
        }

        // Actor: log-softmax, the clipped surrogate and the entropy, and d loss / d logits.
        self.forward(&self.actor, x, m, &mut ws.actor_hidden, &mut ws.logits);
        ws.d_out.clear();
        ws.d_out.resize(m * na, 0.0);
        let mut p = vec![0f32; na];
        for (j, r) in rows.clone().enumerate() {
            let z = &ws.logits[j * na..(j + 1) * na];
            let zmax = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let lse = zmax + z.iter().map(|v| (v - zmax).exp()).sum::<f32>().ln();
            let mut entropy = 0f32;
            for (pi, &zi) in p.iter_mut().zip(z) {
                let logp = zi - lse;
                *pi = logp.exp();
                entropy -= *pi * logp;
            }
            let a = mb.actions[r];
            let logratio = (z[a] - lse) - mb.old_logprob[r];
            let ratio = logratio.exp();
            let adv = mb.advantages[r];
            let unclipped = -adv * ratio;
            let clipped = -adv * ratio.clamp(1.0 - c.clip, 1.0 + c.clip);
            // d surrogate / d log π(a): through the unclipped term, or through the clipped
            // one only while the ratio is inside the range (the clamp passes no gradient).
            let g = if unclipped >= clipped || (ratio - 1.0).abs() <= c.clip {
                -adv * ratio
            } else {
                0.0
            };
            let dz = &mut ws.d_out[j * na..(j + 1) * na];
            for k in 0..na {
                let logp = z[k] - lse;
                let onehot = if k == a { 1.0 } else { 0.0 };
                // −c_e · dH/dz_k, with dH/dz_k = −p_k (log p_k + H).
                dz[k] = scale * (g * (onehot - p[k]) + c.entropy * p[k] * (logp + entropy));
            }
            terms.policy += unclipped.max(clipped) as f64;
            terms.entropy += entropy as f64;
            terms.approx_kl += ((ratio - 1.0) - logratio) as f64;
            if (ratio as f64 - 1.0).abs() > c.clip as f64 {
                terms.clip_fraction += 1.0;
            }
        }
        let mut grad = std::mem::take(&mut ws.grad);
        self.backward(
            &self.actor,
            x,
            m,
            &ws.actor_hidden,
            &ws.d_out,
            &mut ws.d_hidden,
            &mut grad,
        );

        // Critic: the (clipped) squared error and d loss / d value.
        self.forward(&self.critic, x, m, &mut ws.critic_hidden, &mut ws.values);
        ws.d_out.clear();
        ws.d_out.resize(m, 0.0);
        for (j, r) in rows.enumerate() {
            let v = ws.values[j];
            let err = v - mb.returns[r];
            let (loss, dv) = if c.clip_value {
                let dv_old = v - mb.old_values[r];
                let err_clipped = mb.old_values[r] + dv_old.clamp(-c.clip, c.clip) - mb.returns[r];
                if err * err >= err_clipped * err_clipped {
                    (err * err, err)
                } else if dv_old.abs() <= c.clip {
                    (err_clipped * err_clipped, err_clipped)
                } else {
                    (err_clipped * err_clipped, 0.0)
                }
            } else {
                (err * err, err)
            };
            // ½·mean(loss): d/dv = dv / rows, times the value coefficient.
            terms.value += 0.5 * loss as f64;
            ws.d_out[j] = scale * c.value * dv;
        }
        self.backward(
            &self.critic,
            x,
            m,
            &ws.critic_hidden,
            &ws.d_out,
            &mut ws.d_hidden,
            &mut grad,
        );
        ws.grad = grad;

        let s = 1.0 / total_rows as f64;
        terms.policy *= s;
        terms.value *= s;
        terms.entropy *= s;
        terms.approx_kl *= s;
        terms.clip_fraction *= s;
        terms.total =
            terms.policy - c.entropy as f64 * terms.entropy + c.value as f64 * terms.value;
        terms
    }

    /// PPO's loss on `mb` and its gradient with respect to [`params`](Self::params), written
    /// into `grad`. The minibatch runs as [`SHARDS`] parts, the second on `join`'s helper thread
    /// when it has one; the result does
    /// not depend on the thread count.
    pub fn gradient(
        &self,
        mb: &Minibatch<'_>,
        c: &LossCoefficients,
        workspaces: &mut [Workspace; SHARDS],
        grad: &mut Vec<f32>,
        join: &mut SpinPool,
    ) -> LossTerms {
        let m = mb.rows();
        let half = m.div_ceil(SHARDS);
        let [w0, w1] = workspaces;
        let (t0, t1) = join.join(
            || self.shard_gradient(mb, 0..half.min(m), m, c, w0),
            || self.shard_gradient(mb, half.min(m)..m, m, c, w1),
        );
        grad.clear();
        grad.extend(w0.grad.iter().zip(&w1.grad).map(|(a, b)| a + b));
        let mut terms = t0;
        terms.add(&t1);
        terms
    }
}

/// Scales `grad` so that its global L2 norm is at most `max_norm` (PyTorch's
/// `clip_grad_norm_`, as CleanRL uses it); returns the norm before clipping.
pub fn clip_global_norm(grad: &mut [f32], max_norm: f64) -> f64 {
    let norm = grad
        .iter()
        .map(|&g| (g as f64) * (g as f64))
        .sum::<f64>()
        .sqrt();
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        grad.iter_mut().for_each(|g| *g = (*g as f64 * coef) as f32);
    }
    norm
}

/// A `rows × cols` row-major matrix whose columns (if rows ≥ cols) or rows are orthonormal,
/// times `gain`: Gram–Schmidt on standard normal draws.
pub(crate) fn orthogonal(rows: usize, cols: usize, gain: f64, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let (long, short) = (rows.max(cols), rows.min(cols));
    // `short` vectors of length `long`, made orthonormal.
    let mut v: Vec<Vec<f64>> = (0..short)
        .map(|_| (0..long).map(|_| standard_normal(rng)).collect())
        .collect();
    for i in 0..short {
        let (done, rest) = v.split_at_mut(i);
        let vi = &mut rest[0];
        for vj in done.iter() {
            let d: f64 = vi.iter().zip(vj).map(|(a, b)| a * b).sum();
            vi.iter_mut().zip(vj).for_each(|(a, b)| *a -= d * b);
        }
        let n = vi.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
        vi.iter_mut().for_each(|x| *x /= n);
    }
    let mut m = vec![0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            let x = if rows >= cols { v[c][r] } else { v[r][c] };
            m[r * cols + c] = (gain * x) as f32;
        }
    }
    m
}

fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    use rand::RngExt;
    // Box–Muller; 1 − u keeps the logarithm finite.
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random::<f64>();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::prelude::*;
    use burn::tensor::activation::{log_softmax, relu};
    use rand::{RngExt, SeedableRng};

    /// The same loss through burn's autodiff (how PPO computed it before): its value and the
    /// gradient in the flat layout.
    fn burn_gradient(
        net: &ActorCritic,
        mb: &Minibatch<'_>,
        c: &LossCoefficients,
    ) -> (f64, Vec<f32>) {
        let device = Device::flex().autodiff();
        let (m, d, na) = (mb.rows(), net.inputs(), net.actions());
        let tensors = |slots: &[LayerSlot; 3]| -> Vec<(Tensor<2>, Tensor<1>)> {
            slots
                .iter()
                .map(|s| {
                    let (w, b) = s.split(&net.params);
                    let w = Tensor::<2>::from_data(
                        TensorData::new(w.to_vec(), [s.inputs, s.outputs]),
                        &device,
                    );
                    let b =
                        Tensor::<1>::from_data(TensorData::new(b.to_vec(), [s.outputs]), &device);
                    (w.require_grad(), b.require_grad())
                })
                .collect()
        };
        let (actor, critic) = (tensors(&net.actor), tensors(&net.critic));
        let mlp = |layers: &[(Tensor<2>, Tensor<1>)], x: Tensor<2>| {
            let mut h = x;
            for (i, (w, b)) in layers.iter().enumerate() {
                h = h.matmul(w.clone()) + b.clone().unsqueeze_dim(0);
                if i < 2 {
                    h = match net.activation {
                        Activation::Relu => relu(h),
                        Activation::Tanh => h.tanh(),
                    };
                }
            }
            h
        };
        let col = |v: &[f32]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [m, 1]), &device);
        let x = Tensor::<2>::from_data(TensorData::new(mb.obs.to_vec(), [m, d]), &device);
        let mut onehot = vec![0f32; m * na];
        for (r, &a) in mb.actions.iter().enumerate() {
            onehot[r * na + a] = 1.0;
        }
        let oh = Tensor::<2>::from_data(TensorData::new(onehot, [m, na]), &device);
        let logp_all = log_softmax(mlp(&actor, x.clone()), 1);
        let new_lp = (logp_all.clone() * oh).sum_dim(1);
        let entropy = (logp_all.clone().exp() * logp_all).sum_dim(1).neg().mean();
        let ratio = (new_lp - col(mb.old_logprob)).exp();
        let adv = col(mb.advantages);
        let pg1 = adv.clone().neg() * ratio.clone();
        let pg2 = adv.neg() * ratio.clamp(1.0 - c.clip, 1.0 + c.clip);
        let pg_loss = pg1.max_pair(pg2).mean();
        let (ret, old_v) = (col(mb.returns), col(mb.old_values));
        let new_v = mlp(&critic, x);
        let v_loss = if c.clip_value {
            let unclipped = (new_v.clone() - ret.clone()).square();
            let clipped = (old_v.clone() + (new_v - old_v).clamp(-c.clip, c.clip) - ret).square();
            unclipped.max_pair(clipped).mean() * 0.5
        } else {
            (new_v - ret).square().mean() * 0.5
        };
        let loss = pg_loss - entropy * c.entropy + v_loss * c.value;
        let total = loss.clone().into_scalar::<f32>() as f64;
        let grads = loss.backward();
        let mut flat = vec![0f32; net.params.len()];
        for (slots, ts) in [(&net.actor, &actor), (&net.critic, &critic)] {
            for (s, (w, b)) in slots.iter().zip(ts) {
                let gw = w
                    .grad(&grads)
                    .unwrap()
                    .into_data()
                    .try_to_vec::<f32>()
                    .unwrap();
                let gb = b
                    .grad(&grads)
                    .unwrap()
                    .into_data()
                    .try_to_vec::<f32>()
                    .unwrap();
                flat[s.weight..s.weight + gw.len()].copy_from_slice(&gw);
                flat[s.bias..s.bias + gb.len()].copy_from_slice(&gb);
            }
        }
        (total, flat)
    }

    /// The hand-written gradient agrees with burn's autodiff: both activations, with and
    /// without value clipping, ratios inside and outside the clipping range, and a minibatch
    /// whose halves differ in size.
    #[test]
    fn gradient_agrees_with_burn_autodiff() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for (activation, clip_value) in [
            (Activation::Relu, true),
            (Activation::Tanh, true),
            (Activation::Relu, false),
        ] {
            let (d, na, m) = (5, 3, 37);
            let mut net = ActorCritic::new(d, 8, na, activation, 7);
            // Larger output weights than the initialisation's, so that every term matters.
            for p in net.params.iter_mut() {
                *p += rng.random_range(-0.3..0.3);
            }
            let obs: Vec<f32> = (0..m * d).map(|_| rng.random_range(-2.0..2.0)).collect();
            let actions: Vec<usize> = (0..m).map(|_| rng.random_range(0..na)).collect();
            let old_logprob: Vec<f32> = (0..m).map(|_| rng.random_range(-2.0..-0.3)).collect();
            let advantages: Vec<f32> = (0..m).map(|_| rng.random_range(-1.5..1.5)).collect();
            let returns: Vec<f32> = (0..m).map(|_| rng.random_range(-1.0..1.0)).collect();
            let old_values: Vec<f32> = (0..m).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mb = Minibatch {
                obs: &obs,
                actions: &actions,
                old_logprob: &old_logprob,
                advantages: &advantages,
                returns: &returns,
                old_values: &old_values,
            };
            let c = LossCoefficients {
                clip: 0.2,
                clip_value,
                entropy: 0.05,
                value: 0.5,
            };
            let mut grad = Vec::new();
            let terms = net.gradient(
                &mb,
                &c,
                &mut Default::default(),
                &mut grad,
                &mut SpinPool::new(2),
            );
            assert!(
                terms.clip_fraction > 0.1 && terms.clip_fraction < 0.9,
                "{terms:?}"
            );
            let (total, want) = burn_gradient(&net, &mb, &c);
            assert!(
                (terms.total - total).abs() < 1e-5,
                "{} vs {total}",
                terms.total
            );
            for (i, (g, w)) in grad.iter().zip(&want).enumerate() {
                assert!(
                    (g - w).abs() < 1e-5 + 1e-3 * w.abs(),
                    "{activation:?} clip {clip_value}: parameter {i}: {g} vs {w}"
                );
            }
        }
    }

    #[test]
    fn global_norm_clipping_scales_only_above_the_limit() {
        let mut g = vec![3.0, 4.0];
        assert_eq!(clip_global_norm(&mut g, 10.0), 5.0);
        assert_eq!(g, vec![3.0, 4.0]);
        clip_global_norm(&mut g, 0.5);
        let n = (g[0] * g[0] + g[1] * g[1]).sqrt();
        assert!((n - 0.5).abs() < 1e-5 && (g[0] / g[1] - 0.75).abs() < 1e-6);
    }

    #[test]
    fn orthogonal_columns_are_orthonormal() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let (r, c) = (12, 5);
        let m = orthogonal(r, c, 1.0, &mut rng);
        for i in 0..c {
            for j in 0..c {
                let d: f32 = (0..r).map(|k| m[k * c + i] * m[k * c + j]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((d - want).abs() < 1e-5, "{i},{j}: {d}");
            }
        }
    }
}

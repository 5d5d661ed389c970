//! A hand-written forward pass over the exported weights of a [`BranchedMlp`].
//!
//! Closed-loop evaluation runs the network once per simulated step; burn's batch-1 forward is
//! about 10 µs, this one well under 1 µs (no allocation, no dispatch), which keeps evaluation as
//! fast as the simulator. It is tested to agree with burn's forward.

use crate::network::{BranchedMlp, NetworkShape};

/// A dense layer, weights row-major `[inputs][outputs]` (burn's layout).
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// `inputs × outputs` weights.
    pub weight: Vec<f32>,
    /// `outputs` biases.
    pub bias: Vec<f32>,
}

impl Dense {
    /// `out = x · W + b`, optionally followed by ReLU.
    #[inline]
    fn apply(&self, x: &[f32], out: &mut [f32], relu: bool) {
        out[..self.outputs].copy_from_slice(&self.bias);
        for (i, &xi) in x.iter().enumerate().take(self.inputs) {
            if xi == 0.0 {
                continue;
            }
            let row = &self.weight[i * self.outputs..(i + 1) * self.outputs];
            for (o, w) in out.iter_mut().zip(row) {
                *o += xi * w;
            }
        }
        if relu {
            for o in out[..self.outputs].iter_mut() {
                *o = o.max(0.0);
            }
        }
    }

    fn from_linear(l: &burn::nn::Linear) -> Self {
        let [inputs, outputs] = l.weight.val().dims();
        let weight = l
            .weight
            .val()
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 weights");
        let bias = match &l.bias {
            Some(b) => b.val().into_data().try_to_vec::<f32>().expect("f32 biases"),
            None => vec![0.0; outputs],
        };
        Self {
            inputs,
            outputs,
            weight,
            bias,
        }
    }
}

/// The network as plain arrays.
#[derive(Clone, Debug, PartialEq)]
pub struct InferenceMlp {
    /// Shape and bounds.
    pub shape: NetworkShape,
    /// Shared layer.
    pub trunk: Dense,
    /// Per branch: (hidden, output).
    pub branches: Vec<(Dense, Dense)>,
}

impl InferenceMlp {
    /// Copies the weights out of a burn network.
    pub fn from_network(net: &BranchedMlp, shape: &NetworkShape) -> Self {
        Self {
            shape: shape.clone(),
            trunk: Dense::from_linear(&net.trunk),
            branches: net
                .branches
                .iter()
                .map(|b| (Dense::from_linear(&b.hidden), Dense::from_linear(&b.output)))
                .collect(),
        }
    }

    /// Branch `branch`'s action for one (already normalised) input, written into `out`.
    pub fn forward(&self, x: &[f32], branch: usize, out: &mut [f32]) {
        // Stack buffers: the hidden widths are small; fall back to the heap beyond 512.
        let mut h1 = [0f32; 512];
        let mut h2 = [0f32; 512];
        let (t, (hid, outl)) = (&self.trunk, &self.branches[branch]);
        if t.outputs > h1.len() || hid.outputs > h2.len() {
            let mut a = vec![0f32; t.outputs];
            let mut b = vec![0f32; hid.outputs];
            t.apply(x, &mut a, true);
            hid.apply(&a, &mut b, true);
            outl.apply(&b, out, false);
        } else {
            t.apply(x, &mut h1[..t.outputs], true);
            hid.apply(&h1[..t.outputs], &mut h2[..hid.outputs], true);
            outl.apply(&h2[..hid.outputs], out, false);
        }
        for (k, o) in out.iter_mut().enumerate().take(self.shape.outputs()) {
            let (lo, hi) = (self.shape.output_low[k], self.shape.output_high[k]);
            *o = lo + (o.tanh() + 1.0) * 0.5 * (hi - lo);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::prelude::*;

    #[test]
    fn agrees_with_burn() {
        let device = Device::flex();
        let shape = NetworkShape {
            inputs: 7,
            trunk_hidden: 32,
            branch_hidden: 16,
            branches: 2,
            output_low: vec![-0.5, -3.5],
            output_high: vec![0.5, 2.0],
        };
        let net = BranchedMlp::new(&shape, 3, &device);
        let fast = InferenceMlp::from_network(&net, &shape);
        let xs: Vec<f32> = (0..7 * 5)
            .map(|i| ((i * 37 % 11) as f32 - 5.0) / 3.0)
            .collect();
        let batch = Tensor::<2>::from_data(TensorData::new(xs.clone(), [5, 7]), &device);
        let outs = net.forward_all(batch);
        for (b, o) in outs.iter().enumerate() {
            let want = o.clone().into_data().try_to_vec::<f32>().unwrap();
            for r in 0..5 {
                let mut got = [0f32; 2];
                fast.forward(&xs[r * 7..(r + 1) * 7], b, &mut got);
                for k in 0..2 {
                    assert!(
                        (got[k] - want[r * 2 + k]).abs() < 1e-5,
                        "branch {b} row {r}: {got:?} vs {:?}",
                        &want[r * 2..r * 2 + 2]
                    );
                }
            }
        }
    }
}

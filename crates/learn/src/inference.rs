//! A hand-written forward pass over the exported weights of a [`BranchedMlp`].
//!
//! Closed-loop evaluation runs the network once per simulated step; burn's batch-1 forward is
//! about 10 µs, this one well under 1 µs (no allocation, no dispatch), which keeps evaluation as
//! fast as the simulator. It is tested to agree with burn's forward.
//!
//! [`InferenceMlp::forward_batch`] runs a whole batch (a vectorised env's observations) as
//! matrix-matrix products: samples in tiles of 4, outputs in chunks of 16 held in registers,
//! compiled for AVX2 + FMA when the CPU has them (checked at run time) and portable otherwise.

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

/// Rows per register tile of the batched kernel.
const TILE_ROWS: usize = 4;
/// Output columns per register tile.
const TILE_COLS: usize = 16;

/// `out[r] = act(a[r] · W + b)` for `rows` rows of `a` (row stride `dense.inputs`), written with
/// row stride `dense.outputs`. `FMA` selects fused multiply-adds (only where the CPU has them).
#[inline(always)]
fn dense_rows<const FMA: bool>(dense: &Dense, a: &[f32], rows: usize, out: &mut [f32], relu: bool) {
    let (k, n) = (dense.inputs, dense.outputs);
    let madd = |x: f32, w: f32, acc: f32| if FMA { x.mul_add(w, acc) } else { acc + x * w };
    let full = n - n % TILE_COLS;
    let mut r0 = 0;
    while r0 < rows {
        let tr = TILE_ROWS.min(rows - r0);
        if tr == TILE_ROWS {
            let mut j0 = 0;
            while j0 < full {
                let mut acc = [[0f32; TILE_COLS]; TILE_ROWS];
                for row in acc.iter_mut() {
                    row.copy_from_slice(&dense.bias[j0..j0 + TILE_COLS]);
                }
                for kk in 0..k {
                    let w: &[f32; TILE_COLS] = dense.weight[kk * n + j0..kk * n + j0 + TILE_COLS]
                        .try_into()
                        .expect("a tile");
                    for (r, row) in acc.iter_mut().enumerate() {
                        let x = a[(r0 + r) * k + kk];
                        for t in 0..TILE_COLS {
                            row[t] = madd(x, w[t], row[t]);
                        }
                    }
                }
                for (r, row) in acc.iter().enumerate() {
                    let o = &mut out[(r0 + r) * n + j0..(r0 + r) * n + j0 + TILE_COLS];
                    for (d, v) in o.iter_mut().zip(row) {
                        *d = if relu { v.max(0.0) } else { *v };
                    }
                }
                j0 += TILE_COLS;
            }
        }
        // Rows of a partial tile, and columns past the last full chunk: one at a time.
        let (first_col, rows_here) = if tr == TILE_ROWS { (full, tr) } else { (0, tr) };
        if first_col < n {
            for r in r0..r0 + rows_here {
                for j in first_col..n {
                    let mut v = dense.bias[j];
                    for kk in 0..k {
                        v = madd(a[r * k + kk], dense.weight[kk * n + j], v);
                    }
                    out[r * n + j] = if relu { v.max(0.0) } else { v };
                }
            }
        }
        r0 += tr;
    }
}

/// Scratch space of [`InferenceMlp::forward_batch`], reusable across calls.
#[derive(Clone, Debug, Default)]
pub struct BatchScratch {
    features: Vec<f32>,
    gathered: Vec<f32>,
    hidden: Vec<f32>,
    outputs: Vec<f32>,
    rows: Vec<usize>,
}

impl InferenceMlp {
    /// The actions of a batch: `x` holds `n` (already normalised) inputs row by row,
    /// `branch[i]` the branch of row `i`; `out` receives `n × outputs` actions. Agrees with
    /// [`forward`](Self::forward) to float rounding.
    pub fn forward_batch(
        &self,
        x: &[f32],
        branch: &[usize],
        out: &mut [f32],
        scratch: &mut BatchScratch,
    ) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                // SAFETY: the CPU supports the features the function is compiled for.
                unsafe { self.forward_batch_avx2(x, branch, out, scratch) };
                return;
            }
        }
        self.forward_batch_impl::<false>(x, branch, out, scratch);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn forward_batch_avx2(
        &self,
        x: &[f32],
        branch: &[usize],
        out: &mut [f32],
        scratch: &mut BatchScratch,
    ) {
        self.forward_batch_impl::<true>(x, branch, out, scratch);
    }

    #[inline(always)]
    fn forward_batch_impl<const FMA: bool>(
        &self,
        x: &[f32],
        branch: &[usize],
        out: &mut [f32],
        s: &mut BatchScratch,
    ) {
        let n = branch.len();
        let (t, a) = (&self.trunk, self.shape.outputs());
        assert!(x.len() >= n * t.inputs && out.len() >= n * a, "batch sizes");
        s.features.resize(n * t.outputs, 0.0);
        dense_rows::<FMA>(t, x, n, &mut s.features, true);
        for (b, (hid, outl)) in self.branches.iter().enumerate() {
            s.rows.clear();
            s.rows.extend((0..n).filter(|&i| branch[i] == b));
            let m = s.rows.len();
            if m == 0 {
                continue;
            }
            s.gathered.resize(m * t.outputs, 0.0);
            for (k, &r) in s.rows.iter().enumerate() {
                s.gathered[k * t.outputs..(k + 1) * t.outputs]
                    .copy_from_slice(&s.features[r * t.outputs..(r + 1) * t.outputs]);
            }
            s.hidden.resize(m * hid.outputs, 0.0);
            dense_rows::<FMA>(hid, &s.gathered, m, &mut s.hidden, true);
            s.outputs.resize(m * a, 0.0);
            dense_rows::<FMA>(outl, &s.hidden, m, &mut s.outputs, false);
            for (k, &r) in s.rows.iter().enumerate() {
                for c in 0..a {
                    let (lo, hi) = (self.shape.output_low[c], self.shape.output_high[c]);
                    out[r * a + c] = lo + (s.outputs[k * a + c].tanh() + 1.0) * 0.5 * (hi - lo);
                }
            }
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

    /// The batched forward agrees with burn for every row, with mixed branches, odd batch
    /// sizes (partial tiles) and widths that are not multiples of the tile.
    #[test]
    fn batched_agrees_with_burn() {
        let device = Device::flex();
        for (inputs, trunk, branch_hidden, n) in
            [(12, 128, 64, 256), (7, 40, 20, 13), (3, 16, 16, 1)]
        {
            let shape = NetworkShape {
                inputs,
                trunk_hidden: trunk,
                branch_hidden,
                branches: 2,
                output_low: vec![-0.5, -3.5],
                output_high: vec![0.5, 2.0],
            };
            let net = BranchedMlp::new(&shape, 5, &device);
            let fast = InferenceMlp::from_network(&net, &shape);
            let xs: Vec<f32> = (0..inputs * n)
                .map(|i| ((i * 37 % 23) as f32 - 11.0) / 5.0)
                .collect();
            let branch: Vec<usize> = (0..n).map(|i| (i * 7 / 3) % 2).collect();
            let batch = Tensor::<2>::from_data(TensorData::new(xs.clone(), [n, inputs]), &device);
            let want: Vec<Vec<f32>> = net
                .forward_all(batch)
                .into_iter()
                .map(|o| o.into_data().try_to_vec::<f32>().unwrap())
                .collect();
            let mut got = vec![0f32; n * 2];
            fast.forward_batch(&xs, &branch, &mut got, &mut BatchScratch::default());
            for r in 0..n {
                for k in 0..2 {
                    let w = want[branch[r]][r * 2 + k];
                    assert!(
                        (got[r * 2 + k] - w).abs() < 1e-4,
                        "{inputs}/{trunk}/{branch_hidden} row {r}: {} vs {w}",
                        got[r * 2 + k]
                    );
                }
            }
        }
    }
}

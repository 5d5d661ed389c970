//! A hand-written forward pass over the exported weights of a [`BranchedMlp`].
//!
//! Closed-loop evaluation runs the network once per simulated step; burn's batch-1 forward is
//! about 10 µs, this one well under 1 µs (no allocation, no dispatch), which keeps evaluation as
//! fast as the simulator. It is tested to agree with burn's forward.
//!
//! [`InferenceMlp::forward_batch`] runs a whole batch (a vectorised env's observations) as
//! matrix-matrix products in register tiles (6 samples × 32 outputs with AVX-512, 6 × 16 with
//! AVX2 + FMA, 4 × 16 portable; chosen at run time), narrow layers as dot products over
//! transposed weights.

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
    /// The weights transposed, `outputs × inputs` (contiguous per output, for dot products).
    pub weight_t: Vec<f32>,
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
        Self::new(inputs, outputs, weight, bias)
    }

    /// A layer of `inputs × outputs` row-major weights and `outputs` biases.
    pub fn new(inputs: usize, outputs: usize, weight: Vec<f32>, bias: Vec<f32>) -> Self {
        let weight_t = (0..outputs * inputs)
            .map(|i| weight[(i % inputs) * outputs + i / inputs])
            .collect();
        Self {
            inputs,
            outputs,
            weight,
            bias,
            weight_t,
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

/// A register tile of the batched kernel: `ROWS` rows × `COLS` output columns of
/// `act(a · W + b)`, accumulated over the whole input width.
trait Tile {
    const ROWS: usize;
    const COLS: usize;
    /// Rows `r0..r0 + ROWS`, columns `j0..j0 + COLS` of `out`.
    fn run(dense: &Dense, a: &[f32], r0: usize, j0: usize, out: &mut [f32], relu: bool);
}

/// The portable tile, 4 × 16, as arrays the compiler vectorises.
struct PortableTile<const FMA: bool>;

impl<const FMA: bool> Tile for PortableTile<FMA> {
    const ROWS: usize = 4;
    const COLS: usize = 16;

    #[inline(always)]
    fn run(dense: &Dense, a: &[f32], r0: usize, j0: usize, out: &mut [f32], relu: bool) {
        const R: usize = 4;
        const C: usize = 16;
        let (k, n) = (dense.inputs, dense.outputs);
        let mut acc = [[0f32; C]; R];
        for row in acc.iter_mut() {
            row.copy_from_slice(&dense.bias[j0..j0 + C]);
        }
        for kk in 0..k {
            let w: &[f32; C] = dense.weight[kk * n + j0..kk * n + j0 + C]
                .try_into()
                .expect("a tile");
            for (r, row) in acc.iter_mut().enumerate() {
                let x = a[(r0 + r) * k + kk];
                for t in 0..C {
                    row[t] = if FMA {
                        x.mul_add(w[t], row[t])
                    } else {
                        row[t] + x * w[t]
                    };
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            let o = &mut out[(r0 + r) * n + j0..(r0 + r) * n + j0 + C];
            for (d, v) in o.iter_mut().zip(row) {
                *d = if relu { v.max(0.0) } else { *v };
            }
        }
    }
}

/// A SIMD tile of 6 rows × two registers of `$lanes` floats, in intrinsics: twelve accumulators
/// stay in registers (the array version of this shape spilled them), enough independent FMAs to
/// hide their latency. Only reached from a `forward_batch_*` compiled for the instructions.
macro_rules! simd_tile {
    ($(#[$doc:meta])* $name:ident, $lanes:literal, $load:ident, $store:ident, $set1:ident,
     $fma:ident, $max:ident, $zero:ident) => {
        $(#[$doc])*
        #[cfg(target_arch = "x86_64")]
        struct $name;

        #[cfg(target_arch = "x86_64")]
        impl Tile for $name {
            const ROWS: usize = 6;
            const COLS: usize = 2 * $lanes;

            #[inline(always)]
            fn run(dense: &Dense, a: &[f32], r0: usize, j0: usize, out: &mut [f32], relu: bool) {
                use std::arch::x86_64::*;
                const R: usize = 6;
                const L: usize = $lanes;
                let (k, n) = (dense.inputs, dense.outputs);
                assert!(a.len() >= (r0 + R) * k && out.len() >= (r0 + R - 1) * n + j0 + 2 * L);
                assert!(dense.weight.len() >= k * n && j0 + 2 * L <= n && dense.bias.len() >= n);
                // SAFETY: the caller runs on a CPU with these instructions (see the macro's
                // doc); every pointer stays inside the slices, as the asserts above check.
                unsafe {
                    let (w, x, b) = (dense.weight.as_ptr(), a.as_ptr(), dense.bias.as_ptr());
                    let mut acc = [[$load(b.add(j0)), $load(b.add(j0 + L))]; R];
                    for kk in 0..k {
                        let w0 = $load(w.add(kk * n + j0));
                        let w1 = $load(w.add(kk * n + j0 + L));
                        for (r, row) in acc.iter_mut().enumerate() {
                            let xv = $set1(*x.add((r0 + r) * k + kk));
                            row[0] = $fma(xv, w0, row[0]);
                            row[1] = $fma(xv, w1, row[1]);
                        }
                    }
                    let zero = $zero();
                    for (r, row) in acc.iter().enumerate() {
                        let o = out.as_mut_ptr().add((r0 + r) * n + j0);
                        let (v0, v1) = if relu {
                            ($max(row[0], zero), $max(row[1], zero))
                        } else {
                            (row[0], row[1])
                        };
                        $store(o, v0);
                        $store(o.add(L), v1);
                    }
                }
            }
        }
    };
}

simd_tile!(
    /// The AVX2 + FMA tile, 6 × 16.
    Avx2Tile, 8, _mm256_loadu_ps, _mm256_storeu_ps, _mm256_set1_ps, _mm256_fmadd_ps,
    _mm256_max_ps, _mm256_setzero_ps
);
simd_tile!(
    /// The AVX-512 tile, 6 × 32.
    Avx512Tile, 16, _mm512_loadu_ps, _mm512_storeu_ps, _mm512_set1_ps, _mm512_fmadd_ps,
    _mm512_max_ps, _mm512_setzero_ps
);

/// `out[r] = act(a[r] · W + b)` for `rows` rows of `a` (row stride `dense.inputs`), written with
/// row stride `dense.outputs`: full tiles through `T`, the rest as dot products. `FMA` selects
/// fused multiply-adds (only where the CPU has them).
#[inline(always)]
fn dense_rows<const FMA: bool, T: Tile>(
    dense: &Dense,
    a: &[f32],
    rows: usize,
    out: &mut [f32],
    relu: bool,
) {
    let (k, n) = (dense.inputs, dense.outputs);
    let full = n - n % T::COLS;
    let mut r0 = 0;
    while r0 < rows {
        let tr = T::ROWS.min(rows - r0);
        if tr == T::ROWS {
            for j0 in (0..full).step_by(T::COLS) {
                T::run(dense, a, r0, j0, out, relu);
            }
        }
        // Rows of a partial tile: every column; full tiles: the columns past the last chunk
        // (all of a narrow output layer). These run as dot products over the transposed,
        // contiguous weights: a strided scalar loop there was a third of the time.
        let first_col = if tr == T::ROWS { full } else { 0 };
        for r in r0..r0 + tr {
            let x = &a[r * k..(r + 1) * k];
            for j in first_col..n {
                let v = dense.bias[j] + dot::<FMA>(x, &dense.weight_t[j * k..(j + 1) * k]);
                out[r * n + j] = if relu { v.max(0.0) } else { v };
            }
        }
        r0 += tr;
    }
}

/// `x · w` in eight independent lanes (so that it vectorises), summed at the end.
#[inline(always)]
fn dot<const FMA: bool>(x: &[f32], w: &[f32]) -> f32 {
    const LANES: usize = 8;
    let mut acc = [0f32; LANES];
    let (xc, wc) = (x.chunks_exact(LANES), w.chunks_exact(LANES));
    let tail: f32 = xc
        .remainder()
        .iter()
        .zip(wc.remainder())
        .map(|(a, b)| a * b)
        .sum();
    for (xs, ws) in xc.zip(wc) {
        for l in 0..LANES {
            acc[l] = if FMA {
                xs[l].mul_add(ws[l], acc[l])
            } else {
                acc[l] + xs[l] * ws[l]
            };
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// The instruction sets the batched forward is compiled for, chosen at run time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kernel {
    /// AVX-512F: 6 × 32 tiles (about 20 % faster than AVX2 here).
    #[cfg(target_arch = "x86_64")]
    Avx512,
    /// AVX2 + FMA: 6 × 16 tiles.
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// Any CPU.
    Portable,
}

impl Kernel {
    /// Every kernel this CPU can run, fastest first.
    fn available() -> Vec<Kernel> {
        let mut kernels = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") {
                kernels.push(Kernel::Avx512);
            }
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                kernels.push(Kernel::Avx2);
            }
        }
        kernels.push(Kernel::Portable);
        kernels
    }

    /// The fastest kernel this CPU can run (detected once).
    fn detect() -> Kernel {
        static BEST: std::sync::OnceLock<Kernel> = std::sync::OnceLock::new();
        *BEST.get_or_init(|| Kernel::available()[0])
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
        self.forward_batch_with(Kernel::detect(), x, branch, out, scratch);
    }

    /// [`forward_batch`](Self::forward_batch) through a given kernel (one of
    /// [`Kernel::available`]).
    fn forward_batch_with(
        &self,
        kernel: Kernel,
        x: &[f32],
        branch: &[usize],
        out: &mut [f32],
        scratch: &mut BatchScratch,
    ) {
        match kernel {
            // SAFETY: `Kernel::detect`/`available` return these only on CPUs with the features.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => unsafe { self.forward_batch_avx512(x, branch, out, scratch) },
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => unsafe { self.forward_batch_avx2(x, branch, out, scratch) },
            Kernel::Portable => {
                self.forward_batch_impl::<false, PortableTile<false>>(x, branch, out, scratch)
            }
        }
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
        self.forward_batch_impl::<true, Avx2Tile>(x, branch, out, scratch);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn forward_batch_avx512(
        &self,
        x: &[f32],
        branch: &[usize],
        out: &mut [f32],
        scratch: &mut BatchScratch,
    ) {
        self.forward_batch_impl::<true, Avx512Tile>(x, branch, out, scratch);
    }

    #[inline(always)]
    fn forward_batch_impl<const FMA: bool, T: Tile>(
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
        dense_rows::<FMA, T>(t, x, n, &mut s.features, true);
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
            dense_rows::<FMA, T>(hid, &s.gathered, m, &mut s.hidden, true);
            s.outputs.resize(m * a, 0.0);
            dense_rows::<FMA, T>(outl, &s.hidden, m, &mut s.outputs, false);
            for (k, &r) in s.rows.iter().enumerate() {
                for c in 0..a {
                    let (lo, hi) = (self.shape.output_low[c], self.shape.output_high[c]);
                    out[r * a + c] = lo + (s.outputs[k * a + c].tanh() + 1.0) * 0.5 * (hi - lo);
                }
            }
        }
    }
}

/// Rebuilds the inference network from a shape and safetensors bytes (as saved by training).
///
/// The shape comes from a file a user can edit, so it is checked against the weights before
/// anything is allocated ([`check_weights_header`]: a card claiming `trunk_hidden = 10¹²` must
/// not allocate terabytes), and the loaded weights must be finite.
pub fn load_inference(
    shape: &NetworkShape,
    weights: &[u8],
) -> Result<InferenceMlp, crate::LearnError> {
    check_weights_header(shape, weights)?;
    let net = crate::checkpoint::weights_into(
        BranchedMlp::new(shape, 0, &crate::default_device()),
        weights,
    )?;
    let mlp = InferenceMlp::from_network(&net, shape);
    let layers = std::iter::once(("trunk".to_string(), &mlp.trunk)).chain(
        mlp.branches.iter().enumerate().flat_map(|(i, (h, o))| {
            [
                (format!("branches.{i}.hidden"), h),
                (format!("branches.{i}.output"), o),
            ]
        }),
    );
    for (name, layer) in layers {
        if let Some(v) = layer
            .weight
            .iter()
            .chain(&layer.bias)
            .find(|v| !v.is_finite())
        {
            return Err(weights_error(format!(
                "layer {name} holds a non-finite value ({v}); the weights are corrupt"
            )));
        }
    }
    Ok(mlp)
}

fn weights_error(message: String) -> crate::LearnError {
    crate::LearnError::Mismatch {
        path: "weights".into(),
        message,
    }
}

/// The parameters a network of `shape` has: (name, dimensions), in burn's naming.
fn expected_tensors(shape: &NetworkShape) -> Vec<(String, Vec<usize>)> {
    let (t, h, a) = (shape.trunk_hidden, shape.branch_hidden, shape.outputs());
    let mut v = vec![
        ("trunk.weight".to_string(), vec![shape.inputs, t]),
        ("trunk.bias".to_string(), vec![t]),
    ];
    for i in 0..shape.branches.min(1 << 16) {
        v.push((format!("branches.{i}.hidden.weight"), vec![t, h]));
        v.push((format!("branches.{i}.hidden.bias"), vec![h]));
        v.push((format!("branches.{i}.output.weight"), vec![h, a]));
        v.push((format!("branches.{i}.output.bias"), vec![a]));
    }
    v
}

/// Checks, from the safetensors header alone, that `weights` holds every parameter of a
/// network of `shape` as f32 with exactly that shape, inside the file. Nothing the size of the
/// network is allocated, so an absurd shape is refused cheaply.
pub fn check_weights_header(shape: &NetworkShape, weights: &[u8]) -> Result<(), crate::LearnError> {
    // The parameter count in checked arithmetic first: it must fit in the file at 4 bytes each.
    let (t, h, a) = (shape.trunk_hidden, shape.branch_hidden, shape.outputs());
    let per_branch = t
        .checked_mul(h)
        .and_then(|x| x.checked_add(h))
        .and_then(|x| h.checked_mul(a).and_then(|y| x.checked_add(y)))
        .and_then(|x| x.checked_add(a));
    let params = shape
        .inputs
        .checked_mul(t)
        .and_then(|x| x.checked_add(t))
        .and_then(|x| per_branch?.checked_mul(shape.branches)?.checked_add(x))
        .and_then(|x| x.checked_mul(4));
    let describe = || {
        format!(
            "inputs {}, trunk_hidden {t}, branch_hidden {h}, branches {}, outputs {a}",
            shape.inputs, shape.branches
        )
    };
    match params {
        Some(bytes) if bytes <= weights.len() => {}
        _ => {
            return Err(weights_error(format!(
                "the card's network shape ({}) needs more weights than the {}-byte weights file \
                 holds; the card and the weights do not belong together",
                describe(),
                weights.len()
            )))
        }
    }
    if shape.branches == 0 || shape.inputs == 0 || t == 0 || h == 0 || a == 0 {
        return Err(weights_error(format!(
            "the card's network shape ({}) has an empty layer",
            describe()
        )));
    }
    let header_len = weights
        .get(..8)
        .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
        .ok_or_else(|| weights_error("not a safetensors file (shorter than 8 bytes)".into()))?;
    let data_start = usize::try_from(header_len)
        .ok()
        .and_then(|n| n.checked_add(8))
        .filter(|&end| end <= weights.len())
        .ok_or_else(|| {
            weights_error(format!(
                "not a safetensors file (its header claims {header_len} bytes, the file has {})",
                weights.len()
            ))
        })?;
    let header: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&weights[8..data_start])
            .map_err(|e| weights_error(format!("not a safetensors file (header: {e})")))?;
    let data_len = weights.len() - data_start;
    for (name, dims) in expected_tensors(shape) {
        let entry = header.get(&name).ok_or_else(|| {
            weights_error(format!(
                "no tensor {name} in the weights, which a network of this shape ({}) has",
                describe()
            ))
        })?;
        let dtype = entry.get("dtype").and_then(|v| v.as_str());
        let got: Option<Vec<usize>> = entry.get("shape").and_then(|v| {
            v.as_array()?
                .iter()
                .map(|d| d.as_u64().and_then(|d| usize::try_from(d).ok()))
                .collect()
        });
        let offsets: Option<Vec<usize>> = entry.get("data_offsets").and_then(|v| {
            v.as_array()?
                .iter()
                .map(|d| d.as_u64().and_then(|d| usize::try_from(d).ok()))
                .collect()
        });
        if dtype != Some("F32") || got.as_deref() != Some(dims.as_slice()) {
            return Err(weights_error(format!(
                "tensor {name} is {} {:?}; the card's shape ({}) needs F32 {dims:?}",
                dtype.unwrap_or("?"),
                got.unwrap_or_default(),
                describe()
            )));
        }
        let n: usize = dims.iter().product();
        match offsets.as_deref() {
            Some(&[lo, hi]) if lo <= hi && hi <= data_len && hi - lo == 4 * n => {}
            _ => {
                return Err(weights_error(format!(
                    "tensor {name}: its data offsets {offsets:?} do not hold {n} f32 values \
                     inside the file's {data_len} data bytes"
                )))
            }
        }
    }
    Ok(())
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
        for (inputs, trunk, branch_hidden, n) in [
            (12, 128, 64, 256),
            (7, 40, 20, 13),
            (3, 16, 16, 1),
            (9, 96, 48, 77),
        ] {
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
            // Every kernel this CPU has, not only the one `forward_batch` picks.
            for kernel in Kernel::available() {
                let mut got = vec![0f32; n * 2];
                let mut scratch = BatchScratch::default();
                fast.forward_batch_with(kernel, &xs, &branch, &mut got, &mut scratch);
                for r in 0..n {
                    for k in 0..2 {
                        let w = want[branch[r]][r * 2 + k];
                        assert!(
                            (got[r * 2 + k] - w).abs() < 1e-4,
                            "{kernel:?} {inputs}/{trunk}/{branch_hidden} row {r}: {} vs {w}",
                            got[r * 2 + k]
                        );
                    }
                }
            }
        }
    }
}

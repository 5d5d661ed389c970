//! Dense layers over a flat parameter vector: where a layer sits ([`LayerSlot`]), its forward
//! and backward pass, and the matrix products under them. PPO's actor-critic and the CoIL
//! trainer's branched network are both built from these.
//!
//! Why not burn: at these sizes (hidden layers of 64–128 units, minibatches of a few hundred
//! rows) burn's per-operation dispatch, autodiff graph and allocations cost more than the
//! products themselves (actor_critic.rs and imitation.rs give the measurements).

use crate::ppo::Activation;
use serde::{Deserialize, Serialize};

/// Where a dense layer's weights (row-major `inputs × outputs`) and biases sit in the flat
/// parameter vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct LayerSlot {
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// Offset of the weights.
    pub weight: usize,
    /// Offset of the biases.
    pub bias: usize,
}

impl LayerSlot {
    /// The layer's weights and biases in `params`.
    pub fn split<'a>(&self, params: &'a [f32]) -> (&'a [f32], &'a [f32]) {
        (
            &params[self.weight..self.weight + self.inputs * self.outputs],
            &params[self.bias..self.bias + self.outputs],
        )
    }
}

/// `out = act(input · W + b)` for `rows` rows of one layer (`None`: no activation, as on an
/// output layer).
pub(crate) fn forward(
    slot: &LayerSlot,
    params: &[f32],
    input: &[f32],
    rows: usize,
    out: &mut Vec<f32>,
    act: Option<Activation>,
) {
    // The biases are copied in rather than written over zeros: one pass fewer over `out`.
    out.clear();
    for _ in 0..rows {
        out.extend_from_slice(slot.split(params).1);
    }
    product(slot, params, input, rows, out, act);
}

/// [`forward`] into a slice of `rows × outputs` values.
pub(crate) fn forward_into(
    slot: &LayerSlot,
    params: &[f32],
    input: &[f32],
    rows: usize,
    out: &mut [f32],
    act: Option<Activation>,
) {
    let out = &mut out[..rows * slot.outputs];
    let b = slot.split(params).1;
    for row in out.chunks_exact_mut(slot.outputs.max(1)) {
        row.copy_from_slice(b);
    }
    product(slot, params, input, rows, out, act);
}

/// `out = act(out + input · W)`: the rest of a forward pass once `out` holds the biases.
fn product(
    slot: &LayerSlot,
    params: &[f32],
    input: &[f32],
    rows: usize,
    out: &mut [f32],
    act: Option<Activation>,
) {
    let w = slot.split(params).0;
    gemm(
        rows,
        slot.inputs,
        slot.outputs,
        input,
        false,
        w,
        false,
        1.0,
        out,
    );
    match act {
        Some(Activation::Relu) => out.iter_mut().for_each(|v| *v = v.max(0.0)),
        Some(Activation::Tanh) => out.iter_mut().for_each(|v| *v = v.tanh()),
        None => {}
    }
}

/// The backward pass of one layer: `dW += inputᵀ · upstream`, `db += Σ_rows upstream`, and,
/// if asked, the gradient with respect to the pre-activation that produced `input`
/// (= `activated`, through `act`): `d = upstream · Wᵀ ⊙ act′` (`d` holds `rows × inputs`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn backward(
    slot: &LayerSlot,
    params: &[f32],
    input: &[f32],
    rows: usize,
    upstream: &[f32],
    grad: &mut [f32],
    d_input: Option<(&mut [f32], &[f32])>,
    act: Activation,
) {
    let (w, _) = slot.split(params);
    let (i, o) = (slot.inputs, slot.outputs);
    gemm(
        i,
        rows,
        o,
        input,
        true,
        upstream,
        false,
        1.0,
        &mut grad[slot.weight..slot.weight + i * o],
    );
    let gb = &mut grad[slot.bias..slot.bias + o];
    for row in upstream.chunks_exact(o).take(rows) {
        gb.iter_mut().zip(row).for_each(|(g, u)| *g += u);
    }
    if let Some((d, activated)) = d_input {
        let d = &mut d[..rows * i];
        gemm(rows, o, i, upstream, false, w, true, 0.0, d);
        match act {
            // A select, not a branch, so that it vectorises.
            Activation::Relu => d
                .iter_mut()
                .zip(activated)
                .for_each(|(g, &h)| *g = if h > 0.0 { *g } else { 0.0 }),
            Activation::Tanh => d
                .iter_mut()
                .zip(activated)
                .for_each(|(g, &h)| *g *= 1.0 - h * h),
        }
    }
}

/// `c = a·b + beta·c` for `m × k` `a` and `k × n` `b`, both row-major, either one optionally
/// stored transposed (`a` as `k × m`, `b` as `n × k`); `c` is row-major `m × n`.
///
/// Two libraries, by shape, each where it was measured faster on these networks (one
/// 256-row shard, 2×64 layers, on the project's 2-core AVX2 machine): the `gemm` crate
/// everywhere (the 64×64 layers 20 % faster, the one-column critic output 4× faster), but
/// `matrixmultiply` for products whose inner dimension is 1 or 2 (the gradient through the
/// output layer: 3.6 µs against 11.6). Which one runs depends only on the shape, so the
/// results do not depend on the thread count.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    a_transposed: bool,
    b: &[f32],
    b_transposed: bool,
    beta: f32,
    c: &mut [f32],
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(
        a.len() >= m * k && b.len() >= k * n && c.len() >= m * n,
        "gemm shapes"
    );
    let (rsa, csa) = if a_transposed { (1, m) } else { (k, 1) };
    let (rsb, csb) = if b_transposed { (1, k) } else { (n, 1) };
    // SAFETY (both calls): with the strides above, the largest offsets read are
    // (m−1)·rsa + (k−1)·csa < m·k and (k−1)·rsb + (n−1)·csb < k·n, and the largest written
    // (m−1)·n + n−1 < m·n; the asserts check the lengths. `c` does not alias `a` or `b` (a
    // `&mut` borrow).
    if k <= 2 {
        unsafe {
            matrixmultiply::sgemm(
                m,
                k,
                n,
                1.0,
                a.as_ptr(),
                rsa as isize,
                csa as isize,
                b.as_ptr(),
                rsb as isize,
                csb as isize,
                beta,
                c.as_mut_ptr(),
                n as isize,
                1,
            );
        }
        return;
    }
    // `gemm` computes dst = alpha·dst + beta·lhs·rhs (dst not read when `read_dst` is false).
    unsafe {
        ::gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            beta != 0.0,
            a.as_ptr(),
            csa as isize,
            rsa as isize,
            b.as_ptr(),
            csb as isize,
            rsb as isize,
            beta,
            1.0,
            false,
            false,
            false,
            ::gemm::Parallelism::None,
        );
    }
}

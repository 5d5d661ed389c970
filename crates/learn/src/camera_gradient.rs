//! The camera network ([`CameraNetwork`]) as one flat parameter vector: its forward pass and a
//! hand-written gradient of Eq. (1)'s loss, for the camera trainer and the camera policies.
//!
//! Why not burn's autodiff: on this project's 2-core CPU machine burn-flex trained Merge's
//! three-camera network at about 225 samples a second (Cross Traffic's one camera at about
//! 1,000): its convolutions' channel-last copies, patches and serial weight-gradient loops
//! took more time than the products (docs/camera.md gives the profiles), so the camera preset
//! could not finish. Here each convolution is its patches (im2col) times the filters, one
//! [`crate::dense`] product forward and two backward, over channel-last maps, so that a patch
//! row is `kernel` contiguous runs of `kernel × channels` values. A minibatch is encoded in
//! micro-batches of [`MICRO`] samples (the patches stay in cache and are recomputed in the
//! backward pass rather than kept), split into two fixed halves that run on two threads when
//! there are two; the halves' gradients are added in a fixed order, so the weights are the
//! same at any thread count. burn remains the model's definition and file format (the
//! safetensors go through [`FlatCameraNetwork::to_network`]) and the CUDA path; the tests check
//! the forward pass, the gradient and Adam's steps against burn's.
//!
//! Layouts: a convolution's weights are stored `(ky, kx, channel) × filters` (burn's are
//! `filters × channel × ky × kx`), and the dense layer over the last feature map reads it
//! position-major, `(position, channel)` (burn flattens channel-major); the conversions are
//! [`FlatCameraNetwork::from_network`] and [`FlatCameraNetwork::to_network`].

use crate::branched_gradient::{Features, HeadScratch, Heads, SortedBatch};
use crate::camera_network::{CameraNetwork, CameraShape, ConvLayer};
use crate::dense::{self, LayerSlot};
use crate::ppo::Activation;
use burn::module::Param;
use burn::prelude::*;
use std::cell::RefCell;

/// Samples encoded together in one product: enough rows for the products to run at speed,
/// few enough that a micro-batch's patches (Merge: 8 × 400 × 192 values per camera) stay in
/// cache.
pub const MICRO: usize = 8;

/// One convolution of an encoder: its layer, the map it reads and writes, and where its
/// weights sit (a dense layer from `kernel² × channels` patch values to `filters`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvSlot {
    /// Filters, kernel side and stride.
    pub layer: ConvLayer,
    /// Channels of the map it reads.
    pub channels: usize,
    /// Height and width of the map it reads.
    pub input: [usize; 2],
    /// Height and width of the map it writes.
    pub output: [usize; 2],
    /// The weights as a dense layer over patches.
    pub dense: LayerSlot,
}

impl ConvSlot {
    fn positions(&self) -> usize {
        self.output[0] * self.output[1]
    }

    /// Values of one sample's output map.
    fn out_len(&self) -> usize {
        self.positions() * self.layer.filters
    }

    /// Values of one sample's patches.
    fn patch_len(&self) -> usize {
        self.positions() * self.dense.inputs
    }

    /// The patches of one sample's channel-last map `src` into `out`: one row per output
    /// position, its columns `(ky, kx, channel)`, each value through `map`.
    fn patches<T: Copy>(&self, src: &[T], out: &mut [f32], map: impl Fn(T) -> f32) {
        let (k, s, c) = (self.layer.kernel, self.layer.stride, self.channels);
        let (w, run) = (self.input[1], self.layer.kernel * self.channels);
        let mut rows = out.chunks_exact_mut(run);
        for oy in 0..self.output[0] {
            for ox in 0..self.output[1] {
                for ky in 0..k {
                    let start = ((oy * s + ky) * w + ox * s) * c;
                    if let Some(dst) = rows.next() {
                        for (d, &v) in dst.iter_mut().zip(&src[start..start + run]) {
                            *d = map(v);
                        }
                    }
                }
            }
        }
    }

    /// The adjoint of [`ConvSlot::patches`]: adds every patch value of `d_patches` to the
    /// map position it was read from in `d_src` (which the caller zeroes).
    fn add_patches(&self, d_patches: &[f32], d_src: &mut [f32]) {
        let (k, s, c) = (self.layer.kernel, self.layer.stride, self.channels);
        let (w, run) = (self.input[1], self.layer.kernel * self.channels);
        let mut rows = d_patches.chunks_exact(run);
        for oy in 0..self.output[0] {
            for ox in 0..self.output[1] {
                for ky in 0..k {
                    let start = ((oy * s + ky) * w + ox * s) * c;
                    if let Some(src) = rows.next() {
                        for (d, &v) in d_src[start..start + run].iter_mut().zip(src) {
                            *d += v;
                        }
                    }
                }
            }
        }
    }
}

/// One camera's encoder: its convolutions and the dense layer over the last map.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EncoderSlots {
    /// The convolutions, in order.
    pub convs: Vec<ConvSlot>,
    /// The dense layer over the last map (read position-major).
    pub dense: LayerSlot,
}

impl EncoderSlots {
    fn image_len(&self) -> usize {
        let c = &self.convs[0];
        c.input[0] * c.input[1] * c.channels
    }

    /// The patches of convolution `l` for a micro-batch: samples `micro` of the half's maps
    /// (`maps`, per convolution), whose images start at sample `first` of `images` (each
    /// image's bytes scaled to [0, 1]; layers above the first read the map below).
    fn micro_patches(
        &self,
        l: usize,
        images: &[u8],
        first: usize,
        micro: std::ops::Range<usize>,
        maps: &[Vec<f32>],
        patches: &mut Vec<f32>,
    ) {
        let (conv, len) = (&self.convs[l], self.image_len());
        let pl = conv.patch_len();
        patches.resize(micro.len() * pl, 0.0);
        for (j, k) in micro.enumerate() {
            let out = &mut patches[j * pl..(j + 1) * pl];
            if l == 0 {
                let s = first + j;
                conv.patches(&images[s * len..(s + 1) * len], out, |b: u8| {
                    f32::from(b) * (1.0 / 255.0)
                });
            } else {
                let il = self.convs[l - 1].out_len();
                conv.patches(&maps[l - 1][k * il..(k + 1) * il], out, |v: f32| v);
            }
        }
    }
}

/// A [`CameraNetwork`]'s weights in one vector, with its forward pass and gradient.
#[derive(Clone, Debug, PartialEq)]
pub struct FlatCameraNetwork {
    /// Every weight and bias.
    pub params: Vec<f32>,
    /// Per camera, its encoder.
    pub cameras: Vec<EncoderSlots>,
    /// The state encoder.
    pub state: LayerSlot,
    /// Per branch: hidden layer, output layer.
    pub branches: Vec<[LayerSlot; 2]>,
    /// The network's shape and output bounds.
    pub shape: CameraShape,
}

/// A minibatch with images, its samples sorted by branch (`starts`, as in [`SortedBatch`]).
#[derive(Clone, Copy, Debug)]
pub struct CameraBatch<'a> {
    /// Per camera, the samples' images concatenated (bytes, height × width × channels).
    pub images: &'a [&'a [u8]],
    /// Normalised state inputs, `rows × state_inputs`.
    pub state: &'a [f32],
    /// Targets, `rows × outputs`.
    pub y: &'a [f32],
    /// Where each branch's rows start (`branches + 1` entries, the last the row count).
    pub starts: &'a [usize],
}

/// What one half of a minibatch keeps between the forward and the backward pass, and its
/// share of the gradient.
#[derive(Clone, Debug, Default)]
struct Half {
    /// Per camera, per convolution, every sample's output map (after the ReLU).
    maps: Vec<Vec<Vec<f32>>>,
    /// Per camera, every sample's features (after the ReLU).
    features: Vec<Vec<f32>>,
    /// A micro-batch's patches, and their gradient.
    patches: Vec<f32>,
    d_patches: Vec<f32>,
    /// Gradients of two consecutive maps of a micro-batch.
    d_map: Vec<f32>,
    d_below: Vec<f32>,
    /// The half's whole last maps' gradient, and its features' gradient.
    d_last: Vec<f32>,
    d_features: Vec<f32>,
    grad: Vec<f32>,
}

/// Runs `a` and `b` (the two halves of `n` samples) on two threads when the work is worth
/// the hand-over, one after the other otherwise: a single observation (a policy's step, maybe
/// inside the simulator's own parallel loop) is encoded on the calling thread.
fn both(n: usize, a: impl FnOnce() + Send, b: impl FnOnce() + Send) {
    if n >= 2 * MICRO {
        rayon::join(a, b);
    } else {
        a();
        b();
    }
}

/// Scratch of the camera network's passes (kept between minibatches).
#[derive(Clone, Debug, Default)]
pub struct CameraWorkspace {
    halves: [Half; 2],
    state: Vec<f32>,
    features: Vec<f32>,
    d_features: Vec<f32>,
    heads: HeadScratch,
    hidden: Vec<f32>,
    out: Vec<f32>,
}

const RELU: Activation = Activation::Relu;

thread_local! {
    /// A policy's scratch: one sample at a time, on whichever thread steps its environment.
    static SCRATCH: RefCell<CameraWorkspace> = RefCell::default();
}

/// burn's `filters × channels × k × k` filter values as this layout's `(ky, kx, channel) ×
/// filters`, or back (`to_burn`).
fn conv_layout(values: &[f32], slot: &ConvSlot, to_burn: bool) -> Vec<f32> {
    let (f, c, k) = (slot.layer.filters, slot.channels, slot.layer.kernel);
    let mut out = vec![0f32; values.len()];
    for fi in 0..f {
        for ci in 0..c {
            for ky in 0..k {
                for kx in 0..k {
                    let burn = ((fi * c + ci) * k + ky) * k + kx;
                    let flat = ((ky * k + kx) * c + ci) * f + fi;
                    if to_burn {
                        out[burn] = values[flat];
                    } else {
                        out[flat] = values[burn];
                    }
                }
            }
        }
    }
    out
}

/// burn's channel-major rows of the dense layer over the last map (`channel × position`) as
/// this layout's position-major ones, or back (`to_burn`).
fn flatten_layout(values: &[f32], last: &ConvSlot, outputs: usize, to_burn: bool) -> Vec<f32> {
    let (c, p) = (last.layer.filters, last.positions());
    let mut out = vec![0f32; values.len()];
    for ci in 0..c {
        for pi in 0..p {
            let (burn, flat) = ((ci * p + pi) * outputs, (pi * c + ci) * outputs);
            let (src, dst) = if to_burn { (flat, burn) } else { (burn, flat) };
            out[dst..dst + outputs].copy_from_slice(&values[src..src + outputs]);
        }
    }
    out
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap_or_default()
}

impl FlatCameraNetwork {
    /// Where every layer of a network of `shape` sits (the parameters left zero). The shape
    /// must pass [`CameraShape::check`].
    fn layout(shape: &CameraShape) -> Self {
        let mut len = 0;
        let mut slot = |inputs: usize, outputs: usize| {
            let weight = len;
            len += inputs * outputs;
            let bias = len;
            len += outputs;
            LayerSlot {
                inputs,
                outputs,
                weight,
                bias,
            }
        };
        let cameras = shape
            .images
            .iter()
            .map(|im| {
                let (mut channels, mut hw) = (im.channels, [im.height, im.width]);
                let sizes = shape.conv_sizes(*im).unwrap_or_default();
                let convs: Vec<ConvSlot> = shape
                    .layers
                    .iter()
                    .zip(sizes)
                    .map(|(l, out)| {
                        let c = ConvSlot {
                            layer: *l,
                            channels,
                            input: hw,
                            output: out,
                            dense: slot(l.kernel * l.kernel * channels, l.filters),
                        };
                        (channels, hw) = (l.filters, out);
                        c
                    })
                    .collect();
                let flat = convs.last().map_or(0, ConvSlot::out_len);
                EncoderSlots {
                    convs,
                    dense: slot(flat, shape.image_features),
                }
            })
            .collect();
        let state = slot(shape.state_inputs, shape.state_features);
        let branches = (0..shape.branches)
            .map(|_| {
                [
                    slot(shape.features(), shape.branch_hidden),
                    slot(shape.branch_hidden, shape.outputs()),
                ]
            })
            .collect();
        Self {
            params: vec![0.0; len],
            cameras,
            state,
            branches,
            shape: shape.clone(),
        }
    }

    /// A freshly initialised network: [`CameraNetwork::new`]'s weights for `seed`.
    pub fn new(shape: &CameraShape, seed: u64) -> Self {
        Self::from_network(
            &CameraNetwork::new(shape, seed, &crate::default_device()),
            shape,
        )
    }

    /// The weights of `net` (of `shape`, which must pass [`CameraShape::check`]).
    pub fn from_network(net: &CameraNetwork, shape: &CameraShape) -> Self {
        let mut flat = Self::layout(shape);
        let linear = |l: &burn::nn::Linear| {
            let b = l.bias.as_ref().map(|b| values(b.val())).unwrap_or_default();
            (values(l.weight.val()), b)
        };
        let mut parts: Vec<(LayerSlot, Vec<f32>, Vec<f32>)> = Vec::new();
        for (enc, slots) in net.cameras.iter().zip(&flat.cameras) {
            for (conv, slot) in enc.convs.iter().zip(&slots.convs) {
                let w = conv_layout(&values(conv.weight.val()), slot, false);
                let b = conv
                    .bias
                    .as_ref()
                    .map(|b| values(b.val()))
                    .unwrap_or_default();
                parts.push((slot.dense, w, b));
            }
            let (w, b) = linear(&enc.dense);
            if let Some(last) = slots.convs.last() {
                let w = flatten_layout(&w, last, slots.dense.outputs, false);
                parts.push((slots.dense, w, b));
            }
        }
        let (w, b) = linear(&net.state);
        parts.push((flat.state, w, b));
        for (br, [h, o]) in net.branches.iter().zip(&flat.branches) {
            let (w, b) = linear(&br.hidden);
            parts.push((*h, w, b));
            let (w, b) = linear(&br.output);
            parts.push((*o, w, b));
        }
        for (slot, w, b) in parts {
            let n = slot.inputs * slot.outputs;
            if w.len() == n && b.len() == slot.outputs {
                flat.params[slot.weight..slot.weight + n].copy_from_slice(&w);
                flat.params[slot.bias..slot.bias + slot.outputs].copy_from_slice(&b);
            }
        }
        flat
    }

    /// A burn network with these weights on `device` (for the safetensors file and burn's
    /// devices).
    pub fn to_network(&self, device: &Device) -> CameraNetwork {
        let mut net = CameraNetwork::new(&self.shape, 0, device);
        let p = &self.params;
        let bias = |slot: &LayerSlot| {
            Some(Param::from_tensor(Tensor::<1>::from_data(
                TensorData::new(
                    p[slot.bias..slot.bias + slot.outputs].to_vec(),
                    [slot.outputs],
                ),
                device,
            )))
        };
        let weight =
            |slot: &LayerSlot| p[slot.weight..slot.weight + slot.inputs * slot.outputs].to_vec();
        let set = |l: &mut burn::nn::Linear, slot: &LayerSlot, w: Vec<f32>| {
            l.weight = Param::from_tensor(Tensor::<2>::from_data(
                TensorData::new(w, [slot.inputs, slot.outputs]),
                device,
            ));
            l.bias = bias(slot);
        };
        for (enc, slots) in net.cameras.iter_mut().zip(&self.cameras) {
            for (conv, slot) in enc.convs.iter_mut().zip(&slots.convs) {
                let (f, c, k) = (slot.layer.filters, slot.channels, slot.layer.kernel);
                let w = conv_layout(&weight(&slot.dense), slot, true);
                conv.weight = Param::from_tensor(Tensor::<4>::from_data(
                    TensorData::new(w, [f, c, k, k]),
                    device,
                ));
                conv.bias = bias(&slot.dense);
            }
            if let Some(last) = slots.convs.last() {
                let w = flatten_layout(&weight(&slots.dense), last, slots.dense.outputs, true);
                set(&mut enc.dense, &slots.dense, w);
            }
        }
        set(&mut net.state, &self.state, weight(&self.state));
        for (br, [h, o]) in net.branches.iter_mut().zip(&self.branches) {
            set(&mut br.hidden, h, weight(h));
            set(&mut br.output, o, weight(o));
        }
        net
    }

    fn heads(&self) -> Heads<'_> {
        Heads {
            branches: &self.branches,
            low: &self.shape.output_low,
            high: &self.shape.output_high,
        }
    }

    /// Encodes samples `rows` of camera `cam` (`images`: every sample's image) into `half`'s
    /// maps and features.
    fn encode(&self, cam: usize, images: &[u8], rows: std::ops::Range<usize>, half: &mut Half) {
        let (p, enc) = (&self.params, &self.cameras[cam]);
        let n = rows.len();
        let maps = &mut half.maps[cam];
        maps.resize(enc.convs.len(), Vec::new());
        for (map, conv) in maps.iter_mut().zip(&enc.convs) {
            map.resize(n * conv.out_len(), 0.0);
        }
        for m0 in (0..n).step_by(MICRO) {
            let m = MICRO.min(n - m0);
            for (l, conv) in enc.convs.iter().enumerate() {
                let ol = conv.out_len();
                enc.micro_patches(
                    l,
                    images,
                    rows.start + m0,
                    m0..m0 + m,
                    maps,
                    &mut half.patches,
                );
                let dst = &mut maps[l][m0 * ol..(m0 + m) * ol];
                let rows = m * conv.positions();
                dense::forward_into(&conv.dense, p, &half.patches, rows, dst, Some(RELU));
            }
        }
        let last = maps.last().map_or(&[][..], |m| &m[..]);
        dense::forward(&enc.dense, p, last, n, &mut half.features[cam], Some(RELU));
    }

    /// The backward pass of camera `cam`'s encoder over `half`'s samples `rows`, from the
    /// gradient of its features before their ReLU (`half.d_features`, `n × image_features`),
    /// into `half.grad`.
    fn encode_backward(
        &self,
        cam: usize,
        images: &[u8],
        rows: std::ops::Range<usize>,
        half: &mut Half,
    ) {
        let (p, enc) = (&self.params, &self.cameras[cam]);
        let n = rows.len();
        let Some(last) = enc.convs.last() else {
            return;
        };
        let last_map = &half.maps[cam][enc.convs.len() - 1];
        half.d_last.resize(n * last.out_len(), 0.0);
        let d = Some((&mut half.d_last[..], &last_map[..]));
        dense::backward(
            &enc.dense,
            p,
            last_map,
            n,
            &half.d_features,
            &mut half.grad,
            d,
            RELU,
        );
        for m0 in (0..n).step_by(MICRO) {
            let m = MICRO.min(n - m0);
            let ol = last.out_len();
            half.d_map.clear();
            half.d_map
                .extend_from_slice(&half.d_last[m0 * ol..(m0 + m) * ol]);
            for (l, conv) in enc.convs.iter().enumerate().rev() {
                let pl = conv.patch_len();
                let maps = &half.maps[cam];
                enc.micro_patches(
                    l,
                    images,
                    rows.start + m0,
                    m0..m0 + m,
                    maps,
                    &mut half.patches,
                );
                let prow = m * conv.positions();
                if l == 0 {
                    let (patches, grad) = (&half.patches, &mut half.grad);
                    dense::backward(&conv.dense, p, patches, prow, &half.d_map, grad, None, RELU);
                    continue;
                }
                // The patches hold the map below after its ReLU, so masking their gradient
                // by them is masking the map's gradient: the ReLU's derivative.
                half.d_patches.resize(m * pl, 0.0);
                let d = Some((&mut half.d_patches[..], &half.patches[..]));
                let (patches, grad) = (&half.patches, &mut half.grad);
                dense::backward(&conv.dense, p, patches, prow, &half.d_map, grad, d, RELU);
                let il = enc.convs[l - 1].out_len();
                half.d_below.clear();
                half.d_below.resize(m * il, 0.0);
                for j in 0..m {
                    conv.add_patches(
                        &half.d_patches[j * pl..(j + 1) * pl],
                        &mut half.d_below[j * il..(j + 1) * il],
                    );
                }
                std::mem::swap(&mut half.d_map, &mut half.d_below);
            }
        }
    }

    /// The two fixed halves of `n` samples (the second empty when `n` < 2).
    fn halves(n: usize) -> [std::ops::Range<usize>; 2] {
        let mid = n.div_ceil(2);
        [0..mid, mid..n]
    }

    /// Features of `n` samples (`images` per camera, `state` normalised) into `ws.features`
    /// (`n × features`), every camera's maps kept in `ws` for a backward pass.
    fn forward_features(
        &self,
        images: &[&[u8]],
        state: &[f32],
        n: usize,
        ws: &mut CameraWorkspace,
    ) {
        let cams = self.cameras.len();
        let ranges = Self::halves(n);
        let [h0, h1] = &mut ws.halves;
        let run = |half: &mut Half, rows: std::ops::Range<usize>| {
            half.maps.resize(cams, Vec::new());
            half.features.resize(cams, Vec::new());
            for (cam, im) in images.iter().enumerate() {
                self.encode(cam, im, rows.clone(), half);
            }
        };
        both(
            n,
            || run(h0, ranges[0].clone()),
            || run(h1, ranges[1].clone()),
        );
        dense::forward(
            &self.state,
            &self.params,
            state,
            n,
            &mut ws.state,
            Some(RELU),
        );
        let (f, width, sw) = (
            self.shape.features(),
            self.shape.image_features,
            self.shape.state_features,
        );
        ws.features.clear();
        ws.features.resize(n * f, 0.0);
        for (half, rows) in ws.halves.iter().zip(ranges) {
            for (k, r) in rows.enumerate() {
                let row = &mut ws.features[r * f..(r + 1) * f];
                for cam in 0..cams {
                    row[cam * width..(cam + 1) * width]
                        .copy_from_slice(&half.features[cam][k * width..(k + 1) * width]);
                }
                row[cams * width..].copy_from_slice(&ws.state[r * sw..(r + 1) * sw]);
            }
        }
    }

    /// Eq. (1)'s loss on `batch` — the mean over the branches present of each one's mean
    /// weighted L1 error (`weights` per output) — and its gradient, written into `grad`.
    pub fn gradient(
        &self,
        batch: &CameraBatch<'_>,
        weights: &[f32],
        ws: &mut CameraWorkspace,
        grad: &mut Vec<f32>,
    ) -> f64 {
        let p = &self.params;
        let n = *batch.starts.last().unwrap_or(&0);
        grad.clear();
        grad.resize(p.len(), 0.0);
        if n == 0 {
            return 0.0;
        }
        self.forward_features(batch.images, batch.state, n, ws);
        let f = self.shape.features();
        ws.d_features.clear();
        ws.d_features.resize(n * f, 0.0);
        let sorted = SortedBatch {
            x: &[],
            y: batch.y,
            starts: batch.starts,
        };
        let features = Features {
            values: &ws.features,
            width: f,
        };
        let loss = self.heads().gradient(
            p,
            features,
            &sorted,
            weights,
            &mut ws.heads,
            grad,
            &mut ws.d_features,
        );
        let (cams, width) = (self.cameras.len(), self.shape.image_features);
        let ranges = Self::halves(n);
        let d_features = &ws.d_features;
        let [h0, h1] = &mut ws.halves;
        let run = |half: &mut Half, rows: std::ops::Range<usize>| {
            half.grad.clear();
            half.grad.resize(p.len(), 0.0);
            for cam in 0..cams {
                half.d_features.clear();
                for r in rows.clone() {
                    let row = &d_features[r * f + cam * width..r * f + (cam + 1) * width];
                    half.d_features.extend_from_slice(row);
                }
                self.encode_backward(cam, batch.images[cam], rows.clone(), half);
            }
        };
        both(
            n,
            || run(h0, ranges[0].clone()),
            || run(h1, ranges[1].clone()),
        );
        for half in &ws.halves {
            grad.iter_mut().zip(&half.grad).for_each(|(g, h)| *g += h);
        }
        // The state encoder's share: the features' last columns.
        ws.state.clear();
        for r in 0..n {
            ws.state
                .extend_from_slice(&ws.d_features[r * f + cams * width..(r + 1) * f]);
        }
        dense::backward(&self.state, p, batch.state, n, &ws.state, grad, None, RELU);
        loss
    }

    /// The features (`n × features`) of `n` samples: per camera their images concatenated
    /// (bytes, height × width × channels), and their normalised states (`n × state_inputs`).
    pub fn features(
        &self,
        images: &[&[u8]],
        state: &[f32],
        n: usize,
        ws: &mut CameraWorkspace,
    ) -> Vec<f32> {
        self.forward_features(images, state, n, ws);
        ws.features.clone()
    }

    /// The features of one sample, from one image per camera, on scratch kept per thread
    /// (a policy's step).
    pub fn features_one(&self, images: &[&[u8]], state: &[f32]) -> Vec<f32> {
        SCRATCH.with(|ws| self.features(images, state, 1, &mut ws.borrow_mut()))
    }

    /// Branch `b`'s outputs on one sample's features, on scratch kept per thread.
    pub fn branch_one(&self, b: usize, features: &[f32]) -> Vec<f32> {
        SCRATCH.with(|ws| self.branch(b, features, 1, &mut ws.borrow_mut()))
    }

    /// Branch `b`'s outputs (`rows × outputs`) on `rows` rows of `features`.
    pub fn branch(
        &self,
        b: usize,
        features: &[f32],
        rows: usize,
        ws: &mut CameraWorkspace,
    ) -> Vec<f32> {
        let (hidden, out) = (&mut ws.hidden, &mut ws.out);
        self.heads()
            .forward(&self.params, b, features, rows, hidden, out);
        out.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera_network::{image_batch, ImageShape};
    use crate::network::branched_l1_loss;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Two cameras of different sizes and channels, both with a partial last block at the
    /// first layer's stride, two convolutions, three branches.
    fn shape(branches: usize) -> CameraShape {
        let im = |height, width, channels| ImageShape {
            height,
            width,
            channels,
        };
        CameraShape {
            images: vec![im(12, 15, 1), im(11, 11, 3)],
            layers: vec![
                ConvLayer {
                    filters: 4,
                    kernel: 4,
                    stride: 2,
                },
                ConvLayer {
                    filters: 3,
                    kernel: 3,
                    stride: 1,
                },
            ],
            image_features: 6,
            state_inputs: 3,
            state_features: 5,
            branch_hidden: 7,
            branches,
            output_low: vec![-0.5, -3.5],
            output_high: vec![0.5, 2.0],
        }
    }

    /// A network of `shape` with burn's initialisation moved at random (so that some ReLUs
    /// are off and some tanh saturate), and `n` random samples with their branches' starts
    /// (branch `absent` empty).
    struct Case {
        net: FlatCameraNetwork,
        images: Vec<Vec<u8>>,
        state: Vec<f32>,
        y: Vec<f32>,
        starts: Vec<usize>,
    }

    fn case(shape: &CameraShape, n: usize, absent: Option<usize>, seed: u64) -> Case {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut net = FlatCameraNetwork::new(shape, seed);
        net.params
            .iter_mut()
            .for_each(|p| *p += rng.random_range(-0.3..0.3));
        let images = shape
            .images
            .iter()
            .map(|im| (0..n * im.len()).map(|_| rng.random::<u8>()).collect())
            .collect();
        let state = (0..n * 3).map(|_| rng.random_range(-2.0..2.0)).collect();
        let y = (0..n)
            .flat_map(|_| [rng.random_range(-0.5..0.5), rng.random_range(-3.5..2.0)])
            .collect();
        // Rows in branch order: each present branch gets a share.
        let present: Vec<usize> = (0..shape.branches).filter(|&b| Some(b) != absent).collect();
        let mut starts = vec![0; shape.branches + 1];
        for b in 0..shape.branches {
            let k = present.iter().position(|&p| p == b);
            let end = match k {
                Some(k) => n * (k + 1) / present.len(),
                None => starts[b],
            };
            starts[b + 1] = end;
        }
        Case {
            net,
            images,
            state,
            y,
            starts,
        }
    }

    fn images(c: &Case) -> Vec<&[u8]> {
        c.images.iter().map(Vec::as_slice).collect()
    }

    /// burn's tensors of a case, on `device`.
    fn burn_inputs(c: &Case, device: &Device) -> (Vec<Tensor<4>>, Tensor<2>) {
        let n = c.state.len() / 3;
        let ims = c
            .net
            .shape
            .images
            .iter()
            .zip(&c.images)
            .map(|(s, b)| image_batch(b, *s, device))
            .collect();
        let state = Tensor::<2>::from_data(TensorData::new(c.state.clone(), [n, 3]), device);
        (ims, state)
    }

    /// burn's Eq. (1) loss of the case's network and its autodiff gradient, in the flat
    /// layout (the gradient put in a network's place and read as one).
    fn burn_gradient(c: &Case, weights: &[f32]) -> (f64, Vec<f32>) {
        let inner = crate::default_device();
        let device = inner.clone().autodiff();
        let net = c.net.to_network(&device);
        let n = c.state.len() / 3;
        let (ims, state) = burn_inputs(c, &device);
        let target = Tensor::<2>::from_data(TensorData::new(c.y.clone(), [n, 2]), &device);
        let masks: Vec<(Tensor<2>, usize)> = c
            .starts
            .windows(2)
            .map(|w| {
                let m: Vec<f32> = (0..n).map(|r| f32::from(w[0] <= r && r < w[1])).collect();
                (
                    Tensor::<2>::from_data(TensorData::new(m, [n, 1]), &device),
                    w[1] - w[0],
                )
            })
            .collect();
        let scale = Tensor::<2>::from_data(TensorData::new(weights.to_vec(), [1, 2]), &device);
        let loss = branched_l1_loss(&net.forward_all(ims, state), &target, &masks, &scale);
        let value = loss.clone().into_scalar::<f32>() as f64;
        let g = loss.backward();
        let mut out = c.net.to_network(&inner);
        // A branch with no rows is off the loss's graph: its gradient is zero.
        let lin = |l: &mut burn::nn::Linear, from: &burn::nn::Linear| {
            let (w, b) = (l.weight.val(), l.bias.as_ref().unwrap().val());
            let gw = from.weight.grad(&g).unwrap_or_else(|| w.zeros_like());
            let gb = from.bias.as_ref().unwrap().grad(&g);
            l.weight = Param::from_tensor(gw);
            l.bias = Some(Param::from_tensor(gb.unwrap_or_else(|| b.zeros_like())));
        };
        for (enc, from) in out.cameras.iter_mut().zip(&net.cameras) {
            for (conv, f) in enc.convs.iter_mut().zip(&from.convs) {
                conv.weight = Param::from_tensor(f.weight.grad(&g).unwrap());
                conv.bias = Some(Param::from_tensor(
                    f.bias.as_ref().unwrap().grad(&g).unwrap(),
                ));
            }
            lin(&mut enc.dense, &from.dense);
        }
        lin(&mut out.state, &net.state);
        for (b, from) in out.branches.iter_mut().zip(&net.branches) {
            lin(&mut b.hidden, &from.hidden);
            lin(&mut b.output, &from.output);
        }
        (
            value,
            FlatCameraNetwork::from_network(&out, &c.net.shape).params,
        )
    }

    /// The hand-written loss and gradient are burn autodiff's: three branches with one absent,
    /// two branches, the plain network; unequal output weights; batches below and above the
    /// size at which the two halves run in parallel, not multiples of the micro-batch.
    #[test]
    fn gradient_agrees_with_burn_autodiff() {
        for (branches, absent, n, weights) in [
            (3, Some(1), 37, [2.0, 0.36]),
            (2, None, 5, [1.0, 1.0]),
            (1, None, 19, [1.0, 1.0]),
        ] {
            let c = case(&shape(branches), n, absent, 7 + n as u64);
            let (want_loss, want) = burn_gradient(&c, &weights);
            let ims = images(&c);
            let batch = CameraBatch {
                images: &ims,
                state: &c.state,
                y: &c.y,
                starts: &c.starts,
            };
            let mut grad = Vec::new();
            let loss = c
                .net
                .gradient(&batch, &weights, &mut CameraWorkspace::default(), &mut grad);
            assert!((loss - want_loss).abs() < 1e-5, "{loss} vs {want_loss}");
            let moving = grad.iter().filter(|g| g.abs() > 1e-4).count();
            assert!(
                moving > grad.len() / 2,
                "{moving} of {} nonzero",
                grad.len()
            );
            for (i, (g, w)) in grad.iter().zip(&want).enumerate() {
                assert!(
                    (g - w).abs() < 1e-5 + 1e-3 * w.abs(),
                    "{branches} branches, {n} rows: parameter {i}: {g} vs burn's {w}"
                );
            }
        }
    }

    /// The features and every branch's outputs are burn's forward pass, in a batch and one
    /// sample at a time.
    #[test]
    fn forward_agrees_with_burn() {
        let s = shape(2);
        let c = case(&s, 21, None, 3);
        let device = crate::default_device();
        let net = c.net.to_network(&device);
        let (ims, state) = burn_inputs(&c, &device);
        let want_f = values(net.features(ims.clone(), state.clone()));
        let want_out: Vec<Vec<f32>> = net
            .forward_all(ims, state)
            .into_iter()
            .map(values)
            .collect();
        let mut ws = CameraWorkspace::default();
        let got = c.net.features(&images(&c), &c.state, 21, &mut ws);
        let close = |a: f32, b: f32| (a - b).abs() < 1e-5 + 1e-4 * b.abs();
        assert_eq!(got.len(), want_f.len());
        assert!(got.iter().zip(&want_f).all(|(a, b)| close(*a, *b)));
        let f = s.features();
        for (b, want) in want_out.iter().enumerate() {
            let out = c.net.branch(b, &got, 21, &mut ws);
            assert!(
                out.iter().zip(want).all(|(a, b)| close(*a, *b)),
                "branch {b}"
            );
        }
        // One sample, from its own images.
        let r = 13;
        let one: Vec<&[u8]> = s
            .images
            .iter()
            .zip(&c.images)
            .map(|(im, b)| &b[r * im.len()..(r + 1) * im.len()])
            .collect();
        let single = c.net.features_one(&one, &c.state[r * 3..(r + 1) * 3]);
        // One row and 21 rows are blocked differently by the products: equal to rounding.
        assert_eq!(single.len(), f);
        assert!(single.iter().zip(&got[r * f..]).all(|(a, b)| close(*a, *b)));
    }

    /// The weights survive the round trip through burn's network.
    #[test]
    fn round_trips_through_burn() {
        let c = case(&shape(3), 1, None, 5);
        let again = FlatCameraNetwork::from_network(
            &c.net.to_network(&crate::default_device()),
            &c.net.shape,
        );
        assert_eq!(c.net, again);
    }

    /// The gradient does not depend on the thread count (the halves are fixed, and summed
    /// in order).
    #[test]
    fn the_same_gradient_whatever_the_thread_count() {
        let c = case(&shape(2), 40, None, 9);
        let ims = images(&c);
        let batch = CameraBatch {
            images: &ims,
            state: &c.state,
            y: &c.y,
            starts: &c.starts,
        };
        let grad_on = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut grad = Vec::new();
            pool.install(|| {
                c.net.gradient(
                    &batch,
                    &[1.0, 1.0],
                    &mut CameraWorkspace::default(),
                    &mut grad,
                )
            });
            grad
        };
        assert_eq!(grad_on(1), grad_on(2));
    }
}

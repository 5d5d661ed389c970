//! The paper's CARLA network: a convolutional encoder per camera and a fully connected encoder
//! of the ego's location and velocity, concatenated into features; the branched CoIL head
//! (one fully connected branch per mode, Eq. 1) on those features. With one branch it is the
//! plain IL baseline, "the same architecture without branching".
//!
//! The paper gives no layers; ours are the Atari DQN's small encoder (Mnih et al. 2013), which
//! is made for 84×84 frames: 16 filters of 8×8 at stride 4, 32 of 4×4 at stride 2, each with a
//! ReLU, flattened into a dense layer. The high level (PPO) trains on [`CameraNetwork::features`]
//! of the frozen network, computed once per step and shared with the chosen branch.

use crate::network::{seeded_linear, Branch};
use burn::module::Param;
use burn::nn::conv::Conv2d;
use burn::nn::{Linear, PaddingConfig2d, Relu};
use burn::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One camera's image: height × width × channels (row-major, as the cameras write it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImageShape {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// Channels per pixel (1 for detection images, 3 for RGB).
    pub channels: usize,
}

impl ImageShape {
    /// Elements of one image.
    pub fn len(&self) -> usize {
        self.height * self.width * self.channels
    }

    /// Whether the image has no pixels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A convolutional layer of the encoder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConvLayer {
    /// Output channels.
    pub filters: usize,
    /// Square kernel side.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
}

/// The encoder's convolutions (the DQN's: 16 × 8×8 / 4, 32 × 4×4 / 2).
pub const DQN_LAYERS: [ConvLayer; 2] = [
    ConvLayer {
        filters: 16,
        kernel: 8,
        stride: 4,
    },
    ConvLayer {
        filters: 32,
        kernel: 4,
        stride: 2,
    },
];

/// The sizes and output bounds of a [`CameraNetwork`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraShape {
    /// Every camera's image, in the observation's order.
    pub images: Vec<ImageShape>,
    /// The convolutions of each camera's encoder.
    pub layers: Vec<ConvLayer>,
    /// Width of each camera's dense feature layer.
    pub image_features: usize,
    /// Length of the state input (the ego's location and velocity, normalised).
    pub state_inputs: usize,
    /// Width of the state encoder's layer.
    pub state_features: usize,
    /// Width of each branch's hidden layer.
    pub branch_hidden: usize,
    /// Number of branches (modes); 1 for the plain IL baseline.
    pub branches: usize,
    /// Lower bound of each output (action component).
    pub output_low: Vec<f32>,
    /// Upper bound of each output.
    pub output_high: Vec<f32>,
}

impl CameraShape {
    /// The default layers for `images` and `state_inputs`, with `branches` heads bounded by
    /// `low`/`high`.
    pub fn new(
        images: Vec<ImageShape>,
        state_inputs: usize,
        branches: usize,
        low: Vec<f32>,
        high: Vec<f32>,
    ) -> Self {
        Self {
            images,
            layers: DQN_LAYERS.to_vec(),
            image_features: 128,
            state_inputs,
            state_features: 64,
            branch_hidden: 64,
            branches,
            output_low: low,
            output_high: high,
        }
    }

    /// Number of outputs.
    pub fn outputs(&self) -> usize {
        self.output_low.len()
    }

    /// The side lengths after each convolution of an `image`, or an error naming the layer
    /// that does not fit.
    pub fn conv_sizes(&self, image: ImageShape) -> Result<Vec<[usize; 2]>, String> {
        let mut hw = [image.height, image.width];
        let mut out = Vec::new();
        for (i, l) in self.layers.iter().enumerate() {
            if l.stride == 0 || l.kernel == 0 || hw[0] < l.kernel || hw[1] < l.kernel {
                return Err(format!(
                    "convolution {} ({}×{} at stride {}) does not fit a {}×{} input",
                    i + 1,
                    l.kernel,
                    l.kernel,
                    l.stride,
                    hw[0],
                    hw[1]
                ));
            }
            hw = [
                (hw[0] - l.kernel) / l.stride + 1,
                (hw[1] - l.kernel) / l.stride + 1,
            ];
            out.push(hw);
        }
        Ok(out)
    }

    /// Length of the features the heads (and the high level) see.
    pub fn features(&self) -> usize {
        self.images.len() * self.image_features + self.state_features
    }

    /// Checks that every camera fits the layers and that the shape is not degenerate.
    pub fn check(&self) -> Result<(), String> {
        if self.branches == 0 || self.outputs() == 0 || self.output_high.len() != self.outputs() {
            return Err("a camera network needs at least one branch and one bounded output".into());
        }
        if self.layers.is_empty() {
            return Err("a camera network needs at least one convolution".into());
        }
        for im in &self.images {
            if im.is_empty() {
                return Err("an image has no pixels".into());
            }
            self.conv_sizes(*im)?;
        }
        Ok(())
    }
}

/// One camera's encoder: convolutions with ReLUs, flattened into a dense layer with a ReLU.
#[derive(Module, Debug)]
pub struct ConvEncoder {
    /// The convolutions.
    pub convs: Vec<Conv2d>,
    /// The dense layer over the flattened last feature map.
    pub dense: Linear,
    activation: Relu,
}

impl ConvEncoder {
    /// Features `[batch, image_features]` of images `[batch, channels, height, width]`
    /// (values in [0, 1]).
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let mut h = x;
        for (i, c) in self.convs.iter().enumerate() {
            let z = if i == 0 {
                space_to_depth_conv(c, h)
            } else {
                c.forward(h)
            };
            h = self.activation.forward(z);
        }
        let h: Tensor<2> = h.flatten(1, 3);
        self.activation.forward(self.dense.forward(h))
    }
}

/// Per-camera convolutional encoders + a state encoder, concatenated; one branch per mode.
#[derive(Module, Debug)]
pub struct CameraNetwork {
    /// One encoder per camera.
    pub cameras: Vec<ConvEncoder>,
    /// The dense encoder of the ego's location and velocity.
    pub state: Linear,
    /// One branch per mode on the concatenated features.
    pub branches: Vec<Branch>,
    activation: Relu,
    low: Tensor<2>,
    span: Tensor<2>,
}

impl CameraNetwork {
    /// A freshly initialised network on `device`, its weights drawn from a generator seeded
    /// with `seed` (burn's default bounds, U(−k, k) with k = √(1 / fan-in)). The shape must
    /// pass [`CameraShape::check`].
    pub fn new(shape: &CameraShape, seed: u64, device: &Device) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let cameras = shape
            .images
            .iter()
            .map(|im| {
                let mut channels = im.channels;
                let convs = shape
                    .layers
                    .iter()
                    .map(|l| {
                        let c = seeded_conv(channels, *l, &mut rng, device);
                        channels = l.filters;
                        c
                    })
                    .collect();
                let last = shape
                    .conv_sizes(*im)
                    .ok()
                    .and_then(|s| s.last().copied())
                    .unwrap_or([1, 1]);
                let flat = channels * last[0] * last[1];
                ConvEncoder {
                    convs,
                    dense: seeded_linear(flat, shape.image_features, &mut rng, device),
                    activation: Relu::new(),
                }
            })
            .collect();
        let state = seeded_linear(shape.state_inputs, shape.state_features, &mut rng, device);
        let features = shape.features();
        let branches = (0..shape.branches)
            .map(|_| Branch {
                hidden: seeded_linear(features, shape.branch_hidden, &mut rng, device),
                output: seeded_linear(shape.branch_hidden, shape.outputs(), &mut rng, device),
            })
            .collect();
        let a = shape.outputs();
        let row = |v: &[f32]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, a]), device);
        let (low, high) = (row(&shape.output_low), row(&shape.output_high));
        Self {
            cameras,
            state,
            branches,
            activation: Relu::new(),
            span: high - low.clone(),
            low,
        }
    }

    /// The features `[batch, features]` of a batch: one `[batch, channels, height, width]`
    /// tensor per camera (values in [0, 1]) and the state `[batch, state_inputs]`.
    pub fn features(&self, images: Vec<Tensor<4>>, state: Tensor<2>) -> Tensor<2> {
        let mut parts: Vec<Tensor<2>> = self
            .cameras
            .iter()
            .zip(images)
            .map(|(enc, x)| enc.forward(x))
            .collect();
        parts.push(self.activation.forward(self.state.forward(state)));
        Tensor::cat(parts, 1)
    }

    /// Every branch's squashed output `branches × [batch, outputs]` on `features`.
    pub fn heads(&self, features: Tensor<2>) -> Vec<Tensor<2>> {
        self.branches
            .iter()
            .map(|b| {
                let h = self.activation.forward(b.hidden.forward(features.clone()));
                let z = b.output.forward(h);
                self.low.clone() + (z.tanh() + 1.0) * 0.5 * self.span.clone()
            })
            .collect()
    }

    /// Every branch's output for a batch (features, then heads).
    pub fn forward_all(&self, images: Vec<Tensor<4>>, state: Tensor<2>) -> Vec<Tensor<2>> {
        self.heads(self.features(images, state))
    }
}

/// A batch of camera images as the network takes them: `[batch, channels, height, width]`
/// with bytes scaled to [0, 1], from `batch` images stored height × width × channels.
pub fn image_batch(bytes: &[u8], shape: ImageShape, device: &Device) -> Tensor<4> {
    let n = bytes.len() / shape.len().max(1);
    let (h, w, c) = (shape.height, shape.width, shape.channels);
    let mut out = vec![0f32; n * shape.len()];
    let plane = h * w;
    for (img, dst) in bytes
        .chunks_exact(shape.len())
        .zip(out.chunks_exact_mut(shape.len()))
    {
        // HWC → CHW.
        for (p, px) in img.chunks_exact(c).enumerate() {
            for (ch, &v) in px.iter().enumerate() {
                dst[ch * plane + p] = f32::from(v) * (1.0 / 255.0);
            }
        }
    }
    Tensor::<4>::from_data(TensorData::new(out, [n, c, h, w]), device)
}

/// `conv` (unpadded, undilated) of `x` `[batch, channels, height, width]`, computed as the
/// same convolution of the space-to-depth image when the stride divides the kernel.
///
/// Why: burn-flex runs a convolution of few input channels (the image layer: 1 or 3
/// channels) on a direct path whose inner loop strides through memory at the layer's
/// stride; it was 42 % of Cross Traffic's camera training time (`perf`). Folding each
/// s × s block of pixels into channels makes the k × k, stride-s layer an exact
/// (k/s) × (k/s), stride-1 one over s² times the channels, which burn-flex runs through its
/// matrix product. (Writing the whole layer as patches · W in burn's tensor ops was slower
/// still: Cross Traffic's training 620 samples/s against 1,050 this way, same session.)
/// The stored weights keep the usual `[filters, channels, k, k]` layout, so model files do
/// not depend on this; the tests check it against burn's `Conv2d`, values and gradients.
pub fn space_to_depth_conv(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let ([s, _], [k, _]) = (conv.stride, conv.kernel_size);
    if s < 2 || k % s != 0 || conv.dilation != [1, 1] || conv.groups != 1 {
        return conv.forward(x);
    }
    let [n, c, h, w] = x.dims();
    let (hb, wb) = (h / s, w / s);
    // Rows and columns past the last whole block are never read: when s divides k the
    // last window ends at s·(out − 1) + k = s·⌊(h − k)/s⌋ + k ≤ s·⌊h/s⌋.
    let x = if hb * s != h || wb * s != w {
        x.slice([0..n, 0..c, 0..hb * s, 0..wb * s])
    } else {
        x
    };
    // x[b, ch, hb·s + dy, wb·s + dx] → x'[b, (ch, dy, dx), hb, wb].
    let x = x
        .reshape([n, c, hb, s, wb, s])
        .permute([0, 1, 3, 5, 2, 4])
        .reshape([n, c * s * s, hb, wb]);
    // w[f, ch, ky·s + dy, kx·s + dx] → w'[f, (ch, dy, dx), ky, kx].
    let weight = conv.weight.val();
    let [f, _, _, _] = weight.dims();
    let kb = k / s;
    let weight = weight
        .reshape([f, c, kb, s, kb, s])
        .permute([0, 1, 3, 5, 2, 4])
        .reshape([f, c * s * s, kb, kb]);
    burn::tensor::module::conv2d(
        x,
        weight,
        conv.bias.as_ref().map(|b| b.val()),
        burn::tensor::ops::ConvOptions::new([1, 1], [0, 0], [1, 1], 1),
    )
}

/// A convolution without padding and with burn's default bounds, drawn from `rng`.
fn seeded_conv(inputs: usize, layer: ConvLayer, rng: &mut ChaCha8Rng, device: &Device) -> Conv2d {
    let fan_in = inputs * layer.kernel * layer.kernel;
    let k = (1.0 / fan_in.max(1) as f32).sqrt();
    let mut draw = |n: usize| -> Vec<f32> {
        (0..n)
            .map(|_| k * (2.0 * rng.random::<f32>() - 1.0))
            .collect()
    };
    let w = draw(layer.filters * fan_in);
    let b = draw(layer.filters);
    Conv2d {
        weight: Param::from_tensor(Tensor::<4>::from_data(
            TensorData::new(w, [layer.filters, inputs, layer.kernel, layer.kernel]),
            device,
        )),
        bias: Some(Param::from_tensor(Tensor::<1>::from_data(
            TensorData::new(b, [layer.filters]),
            device,
        ))),
        stride: [layer.stride, layer.stride],
        kernel_size: [layer.kernel, layer.kernel],
        dilation: [1, 1],
        groups: 1,
        padding: PaddingConfig2d::Valid,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::branched_l1_loss;
    use burn::optim::{AdamConfig, GradientsParams};

    fn front() -> ImageShape {
        ImageShape {
            height: 84,
            width: 84,
            channels: 1,
        }
    }

    #[test]
    fn the_space_to_depth_form_is_burns_convolution() {
        let device = Device::default();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // Strides dividing the kernel (the default image layer among them), sizes with and
        // without a partial last block, and layers it cannot fold (burn's own, unchanged).
        for (channels, side, kernel, stride) in [
            (1, 84, 8, 4),
            (3, 84, 8, 4),
            (2, 30, 4, 2),
            (2, 23, 6, 3),
            (1, 17, 3, 2),
            (2, 9, 3, 1),
        ] {
            let layer = ConvLayer {
                filters: 5,
                kernel,
                stride,
            };
            let conv = seeded_conv(channels, layer, &mut rng, &device);
            let len = 2 * channels * side * side;
            let x = Tensor::<4>::from_data(
                TensorData::new(
                    (0..len)
                        .map(|i| ((i * 7919) % 257) as f32 / 257.0)
                        .collect::<Vec<f32>>(),
                    [2, channels, side, side],
                ),
                &device,
            );
            let case = format!("{channels}×{side}², {kernel}/{stride}");
            let (burn, ours) = (conv.forward(x.clone()), space_to_depth_conv(&conv, x));
            assert_eq!(burn.dims(), ours.dims(), "{case}");
            let (a, b) = (
                burn.into_data().try_to_vec::<f32>().unwrap(),
                ours.into_data().try_to_vec::<f32>().unwrap(),
            );
            let worst = a
                .iter()
                .zip(&b)
                .map(|(p, q)| (p - q).abs())
                .fold(0f32, f32::max);
            assert!(worst < 1e-5, "{case}: {worst}");
        }
    }

    #[test]
    fn its_gradients_are_burns() {
        let device = Device::default().autodiff();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let layer = ConvLayer {
            filters: 4,
            kernel: 4,
            stride: 2,
        };
        let conv = seeded_conv(3, layer, &mut rng, &device);
        let x = Tensor::<4>::from_data(
            TensorData::new(
                (0..2 * 3 * 10 * 10)
                    .map(|i| ((i * 31) % 17) as f32 / 17.0)
                    .collect::<Vec<f32>>(),
                [2, 3, 10, 10],
            ),
            &device,
        );
        let grads_of = |y: Tensor<4>| {
            let g = (y.clone() * y).sum().backward();
            let w = conv.weight.grad(&g).unwrap().into_data();
            let b = conv.bias.as_ref().unwrap().grad(&g).unwrap().into_data();
            [w, b].map(|d| d.try_to_vec::<f32>().unwrap())
        };
        let (burn, ours) = (
            grads_of(conv.forward(x.clone())),
            grads_of(space_to_depth_conv(&conv, x)),
        );
        for (a, b) in burn.iter().zip(&ours) {
            let worst = a
                .iter()
                .zip(b)
                .map(|(p, q)| (p - q).abs() / p.abs().max(1.0))
                .fold(0f32, f32::max);
            assert!(worst < 1e-4, "{worst}");
        }
    }

    #[test]
    fn shapes_follow_the_layers() {
        let rgb = ImageShape {
            channels: 3,
            ..front()
        };
        let shape = CameraShape::new(vec![front(), rgb], 4, 2, vec![-0.5, -3.0], vec![0.5, 2.0]);
        shape.check().unwrap();
        assert_eq!(shape.conv_sizes(front()).unwrap(), vec![[20, 20], [9, 9]]);
        assert_eq!(shape.features(), 2 * 128 + 64);
        let device = crate::default_device();
        let net = CameraNetwork::new(&shape, 1, &device);
        let images = vec![
            Tensor::<4>::zeros([5, 1, 84, 84], &device),
            Tensor::<4>::ones([5, 3, 84, 84], &device),
        ];
        let state = Tensor::<2>::zeros([5, 4], &device);
        let f = net.features(images.clone(), state.clone());
        assert_eq!(f.dims(), [5, 320]);
        let out = net.forward_all(images, state);
        assert_eq!(out.len(), 2);
        for o in out {
            assert_eq!(o.dims(), [5, 2]);
            let v: Vec<f32> = o.into_data().try_to_vec::<f32>().unwrap();
            assert!(v
                .chunks(2)
                .all(|a| (-0.5..=0.5).contains(&a[0]) && (-3.0..=2.0).contains(&a[1])));
        }
        // The same seed, the same network.
        let again = CameraNetwork::new(&shape, 1, &device);
        let a: Vec<f32> = net.cameras[1].convs[0]
            .weight
            .val()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let b: Vec<f32> = again.cameras[1].convs[0]
            .weight
            .val()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn a_layer_that_does_not_fit_is_named() {
        let tiny = ImageShape {
            height: 12,
            width: 30,
            channels: 1,
        };
        let shape = CameraShape::new(vec![tiny], 4, 1, vec![0.0], vec![1.0]);
        let e = shape.check().unwrap_err();
        assert!(e.contains("convolution 2") && e.contains("2×6"), "{e}");
    }

    #[test]
    fn images_are_scaled_and_turned_channels_first() {
        let shape = ImageShape {
            height: 1,
            width: 2,
            channels: 3,
        };
        let t = image_batch(&[255, 0, 51, 0, 255, 102], shape, &crate::default_device());
        assert_eq!(t.dims(), [1, 3, 1, 2]);
        let v: Vec<f32> = t.into_data().try_to_vec::<f32>().unwrap();
        let want = [1.0, 0.0, 0.0, 1.0, 0.2, 0.4];
        assert!(
            v.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-6),
            "{v:?}"
        );
    }

    /// A small synthetic task: the image holds one white box; branch 0 must output the box's
    /// horizontal position, branch 1 its vertical one (both in [−1, 1]). A network that cannot
    /// see would stay at the mean error of about 0.5.
    #[test]
    fn the_network_learns_where_a_box_is() {
        let im = ImageShape {
            height: 36,
            width: 36,
            channels: 1,
        };
        let mut shape = CameraShape::new(vec![im], 1, 2, vec![-1.0], vec![1.0]);
        shape.layers = vec![
            ConvLayer {
                filters: 8,
                kernel: 4,
                stride: 2,
            },
            ConvLayer {
                filters: 8,
                kernel: 3,
                stride: 2,
            },
        ];
        shape.image_features = 32;
        shape.state_features = 4;
        shape.branch_hidden = 16;
        shape.check().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut sample = |n: usize| {
            let (mut bytes, mut target, mut branch) = (vec![0u8; n * im.len()], vec![], vec![]);
            for k in 0..n {
                let (r, c) = (rng.random_range(0..30usize), rng.random_range(0..30usize));
                for y in r..r + 6 {
                    for x in c..c + 6 {
                        bytes[k * im.len() + y * 36 + x] = 255;
                    }
                }
                let b = k % 2;
                let pos = if b == 0 { c } else { r };
                target.push(pos as f32 / 14.5 - 1.0);
                branch.push(b);
            }
            (bytes, target, branch)
        };
        let device = crate::default_device().autodiff();
        let mut net = CameraNetwork::new(&shape, 3, &device);
        let mut optim = AdamConfig::new().init();
        let ones = Tensor::<2>::ones([1, 1], &device);
        let batch = |bytes: &[u8], target: &[f32], branch: &[usize], device: &Device| {
            let n = target.len();
            let x = image_batch(bytes, im, device);
            let y = Tensor::<2>::from_data(TensorData::new(target.to_vec(), [n, 1]), device);
            let masks: Vec<(Tensor<2>, usize)> = (0..2)
                .map(|b| {
                    let m: Vec<f32> = branch
                        .iter()
                        .map(|&k| f32::from(u8::from(k == b)))
                        .collect();
                    let c = branch.iter().filter(|&&k| k == b).count();
                    (
                        Tensor::<2>::from_data(TensorData::new(m, [n, 1]), device),
                        c,
                    )
                })
                .collect();
            (x, y, masks, Tensor::<2>::zeros([n, 1], device))
        };
        let (vb, vt, vbr) = sample(200);
        let val_loss = |net: &CameraNetwork| {
            let (x, y, masks, state) = batch(&vb, &vt, &vbr, &device);
            let out = net.forward_all(vec![x], state);
            branched_l1_loss(&out, &y, &masks, &ones).into_scalar::<f32>()
        };
        let before = val_loss(&net);
        for _ in 0..300 {
            let (bytes, target, branch) = sample(32);
            let (x, y, masks, state) = batch(&bytes, &target, &branch, &device);
            let loss = branched_l1_loss(&net.forward_all(vec![x], state), &y, &masks, &ones);
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            net = optim.step(2e-3, net, grads);
        }
        let after = val_loss(&net);
        eprintln!("box position L1: {before} → {after}");
        assert!(before > 0.3, "an untrained network already knows: {before}");
        assert!(after < 0.12, "validation L1 {before} → {after}");
    }
}

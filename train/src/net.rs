//! The paper's network: a MobileNetV1-style feature extractor (a strided
//! 3×3 convolution, then 10 depthwise-separable blocks), one more convolution
//! and a fully connected layer to `(cos θ, sin θ)`; width multiplier α.

use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{AdaptiveAvgPool2d, AdaptiveAvgPool2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::{s, Device, Tensor};

/// Output channels (at α = 1) and stride of the 10 depthwise-separable
/// blocks: MobileNetV1's first ten.
pub const BLOCKS: [(usize, usize); 10] = [
    (64, 1),
    (128, 2),
    (128, 1),
    (256, 2),
    (256, 1),
    (512, 2),
    (512, 1),
    (512, 1),
    (512, 1),
    (512, 1),
];

/// Convolution + batch norm + ReLU.
#[derive(Module, Debug)]
pub struct ConvBn {
    conv: Conv2d,
    bn: BatchNorm,
}

impl ConvBn {
    fn new(
        c_in: usize,
        c_out: usize,
        kernel: usize,
        stride: usize,
        groups: usize,
        device: &Device,
    ) -> ConvBn {
        let pad = kernel / 2;
        ConvBn {
            conv: Conv2dConfig::new([c_in, c_out], [kernel, kernel])
                .with_stride([stride, stride])
                .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
                .with_groups(groups)
                .with_bias(false)
                .init(device),
            bn: BatchNormConfig::new(c_out).init(device),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        relu(self.bn.forward(self.conv.forward(x)))
    }

    fn freeze_statistics(mut self) -> ConvBn {
        self.bn.training = Param::from_bool(false);
        self
    }
}

/// One depthwise-separable block: depthwise 3×3, then pointwise 1×1.
#[derive(Module, Debug)]
pub struct Separable {
    depthwise: ConvBn,
    pointwise: ConvBn,
}

/// The heading regressor.
#[derive(Module, Debug)]
pub struct HeadingNet {
    stem: ConvBn,
    blocks: Vec<Separable>,
    head: ConvBn,
    pool: AdaptiveAvgPool2d,
    fc: Linear,
}

/// Width of [`HeadingNet::features`] at width multiplier `alpha`.
pub fn feature_channels(alpha: f64) -> usize {
    scaled(512, alpha)
}

/// Channels scaled by the width multiplier (at least 8).
pub fn scaled(c: usize, alpha: f64) -> usize {
    ((c as f64 * alpha).round() as usize).max(8)
}

impl HeadingNet {
    /// A freshly initialised network with width multiplier `alpha`
    /// (0.25, 0.5 or 1.0 in the paper's family; any value in (0, 1] works).
    pub fn new(alpha: f64, device: &Device) -> HeadingNet {
        let stem_c = scaled(32, alpha);
        let mut c = stem_c;
        let mut blocks = Vec::with_capacity(BLOCKS.len());
        for (out, stride) in BLOCKS {
            let o = scaled(out, alpha);
            blocks.push(Separable {
                depthwise: ConvBn::new(c, c, 3, stride, c, device),
                pointwise: ConvBn::new(c, o, 1, 1, 1, device),
            });
            c = o;
        }
        let head_c = feature_channels(alpha);
        HeadingNet {
            stem: ConvBn::new(3, stem_c, 3, 2, 1, device),
            blocks,
            head: ConvBn::new(c, head_c, 3, 2, 1, device),
            pool: AdaptiveAvgPool2dConfig::new([1, 1]).init(),
            fc: LinearConfig::new(head_c, 2).init(device),
        }
    }

    /// The same network with every batch norm normalising by its running
    /// statistics in training too, as it does in inference; scale and shift
    /// still train. For fine-tuning: batch statistics of 16 crops plus one
    /// sequence's near-identical frames differ from the running ones, so a
    /// network trained through them is not quite the one exported.
    pub fn with_frozen_statistics(self) -> HeadingNet {
        HeadingNet {
            stem: self.stem.freeze_statistics(),
            blocks: self
                .blocks
                .into_iter()
                .map(|b| Separable {
                    depthwise: b.depthwise.freeze_statistics(),
                    pointwise: b.pointwise.freeze_statistics(),
                })
                .collect(),
            head: self.head.freeze_statistics(),
            pool: self.pool,
            fc: self.fc,
        }
    }

    /// The same network with the stem and the first `blocks` of the
    /// [`BLOCKS`] keeping the weights they have (no gradient reaches them;
    /// their batch norms still follow `with_frozen_statistics` or not): for
    /// fine-tuning on few labels, only the later layers adapt. 0 changes
    /// nothing; above the network's count every block is kept.
    pub fn with_frozen_layers(self, blocks: usize) -> HeadingNet {
        if blocks == 0 {
            return self;
        }
        HeadingNet {
            stem: self.stem.no_grad(),
            blocks: self
                .blocks
                .into_iter()
                .enumerate()
                .map(|(i, b)| if i < blocks { b.no_grad() } else { b })
                .collect(),
            head: self.head,
            pool: self.pool,
            fc: self.fc,
        }
    }

    /// `[N, 3, 192, 192]` normalised crops → `[N, 2]` `(cos θ, sin θ)`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        self.heading(self.features(x))
    }

    /// The pooled features the last layer reads: `[N, 3, 192, 192]` →
    /// `[N, feature_channels(α)]`. What an auxiliary training head
    /// ([`crate::landmarks`]) reads too.
    pub fn features(&self, x: Tensor<4>) -> Tensor<2> {
        let mut x = self.stem.forward(x);
        for b in &self.blocks {
            x = b.pointwise.forward(b.depthwise.forward(x));
        }
        let x = self.pool.forward(self.head.forward(x));
        let [n, c, _, _] = x.dims();
        x.reshape([n, c])
    }

    /// The last layer: [`features`](Self::features) → `(cos θ, sin θ)`.
    pub fn heading(&self, features: Tensor<2>) -> Tensor<2> {
        self.fc.forward(features)
    }

    /// [`forward`](Self::forward) on the crops and on their mirror images
    /// (left–right), averaged. A mirrored crop shows the heading π − θ, so
    /// the mirror's prediction `(c, s)` votes for `(−c, s)`. The result is
    /// exactly mirror-equivariant and costs two forward passes; exported with
    /// `hde-train export --mirror-average`.
    pub fn forward_mirror_averaged(&self, x: Tensor<4>) -> Tensor<2> {
        // A slice with step −1 over the columns: burn-onnx 0.22 exports no
        // `flip`, and ONNX Runtime's Gather on the last axis (the other way
        // to write it) costs about 0.4 of a forward pass.
        let mirrored = x.clone().slice(s![.., .., .., ..;-1]);
        let a = self.forward(x);
        let b = self.forward(mirrored);
        let [n, _] = a.dims();
        let cos = a.clone().slice([0..n, 0..1]) - b.clone().slice([0..n, 0..1]);
        let sin = a.slice([0..n, 1..2]) + b.slice([0..n, 1..2]);
        Tensor::cat(vec![cos, sin], 1).mul_scalar(0.5)
    }
}

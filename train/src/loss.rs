//! The losses of the paper: MSE on labeled `(cos, sin)` and the temporal
//! continuity loss on an unlabeled sequence, Eq. 2 (similarity-weighted
//! output distance with a small threshold) or Eq. 6 (triplet ranking, no
//! hyper-parameter).

use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};

/// Which continuity loss.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Continuity {
    /// Eq. 2 with S = e^{−α|Δn|} and D − threshold clipped at 0.
    Similarity {
        /// Decay α of the similarity.
        alpha: f64,
        /// Output distance tolerated between samples.
        threshold: f64,
    },
    /// Eq. 6: for anchors a, p, n with |a−p| < |a−n|, max(0, D(a,p) − D(a,n)).
    Triplet,
}

/// Mean squared error per sample: mean over the batch of ‖y − ŷ‖².
pub fn mse(pred: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    let [n, _] = pred.dims();
    (pred - target).powf_scalar(2.0).sum().div_scalar(n as f64)
}

/// Pairwise Euclidean distances of the rows of `f` (`[T, 2]` → `[T, T]`);
/// a small ε keeps the gradient finite at zero distance.
pub fn pairwise_distances(f: Tensor<2>) -> Tensor<2> {
    let [t, d] = f.dims();
    let a = f.clone().reshape([t, 1, d]);
    let b = f.reshape([1, t, d]);
    (a - b)
        .powf_scalar(2.0)
        .sum_dim(2)
        .reshape([t, t])
        .add_scalar(1e-8)
        .sqrt()
}

/// Continuity loss of one sequence's outputs `f` (`[T, 2]`, frame order).
pub fn continuity(f: Tensor<2>, kind: Continuity, device: &Device) -> Tensor<1> {
    let [t, _] = f.dims();
    let dist = pairwise_distances(f);
    match kind {
        Continuity::Similarity { alpha, threshold } => {
            let mut w = vec![0f32; t * t];
            for i in 0..t {
                for j in 0..t {
                    if i != j {
                        w[i * t + j] = (-alpha * i.abs_diff(j) as f64).exp() as f32;
                    }
                }
            }
            let pairs = (t * (t - 1)).max(1) as f64;
            let s = Tensor::<2>::from_data(TensorData::new(w, [t, t]), device);
            (relu(dist.sub_scalar(threshold)) * s)
                .sum()
                .div_scalar(pairs)
        }
        Continuity::Triplet => {
            let mut m = vec![0f32; t * t * t];
            let mut count = 0usize;
            for a in 0..t {
                for p in 0..t {
                    for n in 0..t {
                        if p != a && a.abs_diff(p) < a.abs_diff(n) {
                            m[(a * t + p) * t + n] = 1.0;
                            count += 1;
                        }
                    }
                }
            }
            let mask = Tensor::<3>::from_data(TensorData::new(m, [t, t, t]), device);
            let dp = dist.clone().reshape([t, t, 1]);
            let dn = dist.reshape([t, 1, t]);
            (relu(dp - dn) * mask).sum().div_scalar(count.max(1) as f64)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seq(values: &[(f32, f32)]) -> (Tensor<2>, Device) {
        let device = Device::default();
        let flat: Vec<f32> = values.iter().flat_map(|&(a, b)| [a, b]).collect();
        (
            Tensor::<2>::from_data(TensorData::new(flat, [values.len(), 2]), &device),
            device,
        )
    }

    fn value(t: Tensor<1>) -> f32 {
        t.into_scalar::<f32>()
    }

    #[test]
    fn mse_is_the_mean_squared_norm() {
        let (p, _) = seq(&[(1.0, 0.0), (0.0, 1.0)]);
        let (t, _) = seq(&[(0.0, 0.0), (0.0, 0.0)]);
        assert!((value(mse(p, t)) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn triplet_loss_is_zero_for_outputs_ordered_like_time_and_positive_otherwise() {
        let smooth: Vec<(f32, f32)> = (0..6)
            .map(|i| ((i as f32 * 0.2).cos(), (i as f32 * 0.2).sin()))
            .collect();
        let (f, d) = seq(&smooth);
        assert!(value(continuity(f, Continuity::Triplet, &d)) < 1e-3);
        let mut jumpy = smooth.clone();
        jumpy.swap(1, 4);
        let (f, d) = seq(&jumpy);
        assert!(value(continuity(f, Continuity::Triplet, &d)) > 0.01);
    }

    #[test]
    fn similarity_loss_tolerates_the_threshold_and_weights_pairs_by_frame_distance() {
        let kind = Continuity::Similarity {
            alpha: 0.5,
            threshold: 0.1,
        };
        let (f, d) = seq(&[(1.0, 0.0), (1.0, 0.05), (1.0, 0.0)]);
        assert!(
            value(continuity(f, kind, &d)) < 1e-6,
            "within the threshold"
        );
        // A jump after the first frame: pairs (0,1) and (0,2) are √2 apart,
        // weighted e^{-0.5} and e^{-1}, each counted in both orders, over the
        // 3·2 ordered pairs.
        let (f, d) = seq(&[(1.0, 0.0), (0.0, 1.0), (0.0, 1.0)]);
        let expected = 2.0 * ((-0.5f64).exp() + (-1.0f64).exp()) * (2f64.sqrt() - 0.1) / 6.0;
        let got = value(continuity(f, kind, &d)) as f64;
        assert!((got - expected).abs() < 1e-4, "{got} vs {expected}");
    }
}

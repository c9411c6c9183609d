//! Function-preserving widening of a trained network (Net2WiderNet, Chen,
//! Goodfellow and Shlens, ICLR 2016), so a wider network (α = 0.5) can start
//! from a trained narrow one (α = 0.25) instead of from random weights.
//!
//! Every channel of the wide network is a copy of channel `c mod C` of the
//! narrow one: a layer's output channels, batch-norm parameters and
//! statistics, and depthwise kernels are repeated. Where a layer *reads*
//! repeated channels (a pointwise or full convolution's input dimension, the
//! fully connected layer's input) each of the `m` copies of a weight gets
//! `w / m + ε_k` with `Σ_k ε_k = 0`: the copies' inputs are equal, so the sum
//! — and the network's output — is exactly the narrow network's, while the
//! unequal outgoing weights give the copies unequal gradients, so they part
//! once training starts (without `ε` they would stay twins forever).
//!
//! ```
//! use hde_train::widen::{widen_values, Split};
//! use rand::SeedableRng;
//!
//! // A 1×2 matrix (one output, two inputs) widened to 2×4.
//! let w = [1.0, -2.0];
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
//! let wide = widen_values(&w, &[1, 2], &[2, 4], Split::Dim(1), 0.1, &mut rng)?;
//! // Duplicated inputs x = (3, 5, 3, 5) give both outputs 1·3 − 2·5.
//! let x = [3.0, 5.0, 3.0, 5.0];
//! for row in wide.chunks(4) {
//!     let y: f32 = row.iter().zip(x).map(|(w, x)| w * x).sum();
//!     assert!((y + 7.0).abs() < 1e-5);
//! }
//! # Ok::<(), hde_train::widen::WidenError>(())
//! ```

use rand::Rng;

/// A tensor cannot be widened to the requested shape.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WidenError {
    /// Ranks differ, or a dimension is not a whole multiple of the narrow one.
    #[error(
        "cannot widen {from:?} to {to:?}: each dimension must be a whole multiple of the \
         narrow network's (widen α = 0.25 to 0.5 or 1.0, or 0.5 to 1.0)"
    )]
    Shape {
        /// The narrow tensor's shape.
        from: Vec<usize>,
        /// The wide tensor's shape.
        to: Vec<usize>,
    },
    /// `values` does not hold `from`'s element count.
    #[error("{values} values for shape {from:?}")]
    Length {
        /// Values given.
        values: usize,
        /// The shape they should fill.
        from: Vec<usize>,
    },
}

/// Which dimension of a tensor reads the previous layer's channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    /// None (a batch-norm vector, a bias): every element is copied.
    None,
    /// This one: its copies share the weight (plus zero-sum noise).
    Dim(usize),
}

impl Split {
    /// The input dimension of a [`HeadingNet`](crate::net::HeadingNet)
    /// parameter of `rank`: convolution weights are `[out, in / groups, kh,
    /// kw]`, burn's linear weight is `[in, out]`, vectors have none.
    pub fn of_rank(rank: usize) -> Split {
        match rank {
            4 => Split::Dim(1),
            2 => Split::Dim(0),
            _ => Split::None,
        }
    }
}

/// `values` of shape `from` (row-major) widened to `to`: element `i` of the
/// result is element `i mod from` (per dimension) of the input, divided by
/// the repeat count of the [`Split`] dimension, plus uniform noise of
/// amplitude `noise · std(values) / m` that sums to zero over each weight's
/// `m` copies.
pub fn widen_values(
    values: &[f32],
    from: &[usize],
    to: &[usize],
    split: Split,
    noise: f32,
    rng: &mut impl Rng,
) -> Result<Vec<f32>, WidenError> {
    let shape_err = || WidenError::Shape {
        from: from.to_vec(),
        to: to.to_vec(),
    };
    if from.len() != to.len()
        || from
            .iter()
            .zip(to)
            .any(|(&f, &t)| f == 0 || t < f || t % f != 0)
    {
        return Err(shape_err());
    }
    if values.len() != from.iter().product::<usize>() {
        return Err(WidenError::Length {
            values: values.len(),
            from: from.to_vec(),
        });
    }
    let strides = |shape: &[usize]| {
        let mut s = vec![1usize; shape.len()];
        for d in (0..shape.len().saturating_sub(1)).rev() {
            s[d] = s[d + 1] * shape[d + 1];
        }
        s
    };
    let (from_strides, to_strides) = (strides(from), strides(to));
    let split = match split {
        Split::Dim(d) if d < to.len() && to[d] > from[d] => Some(d),
        Split::Dim(d) if d >= to.len() => return Err(shape_err()),
        _ => None,
    };
    let m = split.map_or(1, |d| to[d] / from[d]);
    let scale = 1.0 / m as f32;
    let total: usize = to.iter().product();
    let mut out = Vec::with_capacity(total);
    let mut idx = vec![0usize; to.len()];
    for flat in 0..total {
        let mut rest = flat;
        for d in 0..to.len() {
            idx[d] = rest / to_strides[d];
            rest %= to_strides[d];
        }
        let src: usize = (0..to.len())
            .map(|d| (idx[d] % from[d]) * from_strides[d])
            .sum();
        out.push(values[src] * scale);
    }
    let Some(d) = split else {
        return Ok(out);
    };
    let mean = values.iter().sum::<f32>() / values.len() as f32;
    let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / values.len() as f32).sqrt();
    let amplitude = noise * std * scale;
    if amplitude == 0.0 {
        return Ok(out);
    }
    // For every element whose split index is a first copy, the m copies
    // along that dimension get zero-sum noise.
    let block = from[d] * to_strides[d];
    let mut eps = vec![0.0f32; m];
    for flat in 0..total {
        let along = (flat / to_strides[d]) % to[d];
        if along >= from[d] {
            continue;
        }
        for e in eps.iter_mut() {
            *e = rng.random_range(-1.0f32..1.0) * amplitude;
        }
        let mean = eps.iter().sum::<f32>() / m as f32;
        for (k, e) in eps.iter().enumerate() {
            out[flat + k * block] += e - mean;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::SeedableRng;

    fn rng() -> rand_chacha::ChaCha8Rng {
        rand_chacha::ChaCha8Rng::seed_from_u64(7)
    }

    #[test]
    fn vectors_and_output_dimensions_are_copied() {
        let v = widen_values(&[1.0, 2.0], &[2], &[4], Split::None, 0.5, &mut rng()).unwrap();
        assert_eq!(v, [1.0, 2.0, 1.0, 2.0]);
        // A depthwise kernel [C, 1, kh, kw]: its input dimension is 1, so
        // nothing is split and every channel's kernel is copied exactly.
        let k: Vec<f32> = (0..2 * 4).map(|i| i as f32).collect();
        let v = widen_values(
            &k,
            &[2, 1, 2, 2],
            &[4, 1, 2, 2],
            Split::Dim(1),
            0.5,
            &mut rng(),
        )
        .unwrap();
        assert_eq!(v[..8], k[..]);
        assert_eq!(v[8..], k[..]);
    }

    #[test]
    fn split_copies_share_the_weight_but_differ() {
        let w = [0.5, -1.5, 2.0, 0.25];
        let v = widen_values(&w, &[2, 2], &[2, 4], Split::Dim(1), 0.2, &mut rng()).unwrap();
        for r in 0..2 {
            for c in 0..2 {
                let (a, b) = (v[r * 4 + c], v[r * 4 + c + 2]);
                assert!((a + b - w[r * 2 + c]).abs() < 1e-6, "{a} + {b}");
                assert!(a != b, "noise breaks the symmetry");
            }
        }
        let exact = widen_values(&w, &[2, 2], &[2, 4], Split::Dim(1), 0.0, &mut rng()).unwrap();
        assert_eq!(exact, [0.25, -0.75, 0.25, -0.75, 1.0, 0.125, 1.0, 0.125]);
    }

    #[test]
    fn shapes_that_are_not_whole_multiples_are_refused() {
        let e = widen_values(&[1.0; 6], &[2, 3], &[4, 4], Split::Dim(1), 0.0, &mut rng());
        assert!(matches!(e, Err(WidenError::Shape { .. })), "{e:?}");
        let e = widen_values(&[1.0; 6], &[2, 3], &[2], Split::None, 0.0, &mut rng());
        assert!(matches!(e, Err(WidenError::Shape { .. })), "{e:?}");
        let e = widen_values(&[1.0; 5], &[2, 3], &[4, 6], Split::None, 0.0, &mut rng());
        assert!(matches!(e, Err(WidenError::Length { .. })), "{e:?}");
    }

    proptest! {
        /// A widened matrix applied to duplicated inputs gives duplicated
        /// outputs equal to the narrow matrix's: the function is preserved
        /// whatever the noise.
        #[test]
        fn widened_layers_compute_the_narrow_function(
            out in 1usize..5, inp in 1usize..5, mo in 1usize..4, mi in 1usize..4,
            noise in 0.0f32..1.0, seed in 0u64..1000,
            w in proptest::collection::vec(-2.0f32..2.0, 16),
            x in proptest::collection::vec(-2.0f32..2.0, 4),
        ) {
            let w = &w[..out * inp];
            let x = &x[..inp];
            let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let wide = widen_values(w, &[out, inp], &[out * mo, inp * mi], Split::Dim(1), noise, &mut r)
                .unwrap();
            let xw: Vec<f32> = (0..inp * mi).map(|i| x[i % inp]).collect();
            for o in 0..out * mo {
                let y: f32 = (0..inp * mi).map(|i| wide[o * inp * mi + i] * xw[i]).sum();
                let want: f32 = (0..inp).map(|i| w[(o % out) * inp + i] * x[i]).sum();
                prop_assert!((y - want).abs() < 1e-4, "{y} vs {want}");
            }
        }
    }
}

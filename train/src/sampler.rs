//! How the training batches are drawn: the labeled crops (by folder
//! weight, then class, then crop) and the unlabeled windows for the
//! continuity loss.

use std::collections::BTreeMap;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::data::{Class, Dataset};

/// How a labeled batch is drawn from the labeled crops: uniformly over the
/// crops, or (balanced) uniformly over the classes and then over that class's
/// crops.
///
/// ```
/// use hde_train::sampler::LabeledSampler;
/// use rand::SeedableRng;
///
/// // Crops 0..3 are persons (class 1), crop 3 is the one car (class 2).
/// let s = LabeledSampler::new(vec![(0, 1), (1, 1), (2, 1), (3, 2)], true);
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
/// let cars = (0..1000).filter(|_| s.draw(&mut rng) == 3).count();
/// assert!((400..600).contains(&cars)); // half the draws, not a quarter
/// ```
#[derive(Debug, Clone)]
pub struct LabeledSampler {
    /// Per training folder, its weight and its crop indices, one group per
    /// class (one group when not balanced).
    sources: Vec<(f64, Vec<Vec<usize>>)>,
}

impl LabeledSampler {
    /// A sampler over `(crop index, class)` pairs.
    pub fn new(labeled: Vec<(usize, Class)>, balance_classes: bool) -> LabeledSampler {
        let labeled = labeled.into_iter().map(|(i, c)| (i, c, 0)).collect();
        LabeledSampler::with_mix(labeled, balance_classes, &[])
    }

    /// A sampler over `(crop index, class, folder)`: a folder first, by the
    /// weights in `mix` (empty: by its share of the crops), then a class
    /// (balanced) and a crop. Folders without a weight in a non-empty
    /// `mix` are never drawn.
    pub fn with_mix(
        labeled: Vec<(usize, Class, u16)>,
        balance_classes: bool,
        mix: &[f64],
    ) -> LabeledSampler {
        let mut by_source: BTreeMap<u16, BTreeMap<Class, Vec<usize>>> = BTreeMap::new();
        for (i, c, s) in labeled {
            let class = if balance_classes { c } else { 0 };
            by_source
                .entry(s)
                .or_default()
                .entry(class)
                .or_default()
                .push(i);
        }
        let sources = by_source
            .into_iter()
            .filter_map(|(s, groups)| {
                let n: usize = groups.values().map(Vec::len).sum();
                let w = if mix.is_empty() {
                    n as f64
                } else {
                    mix.get(s as usize).copied().unwrap_or(0.0)
                };
                (w > 0.0).then(|| (w, groups.into_values().collect()))
            })
            .collect();
        LabeledSampler { sources }
    }

    /// Whether there is nothing to draw.
    pub fn is_empty(&self) -> bool {
        self.sources.is_empty()
    }

    /// One crop index. Panics if [`is_empty`](Self::is_empty).
    pub fn draw(&self, rng: &mut ChaCha8Rng) -> usize {
        // One folder and one group draw nothing, so plain runs keep their
        // batches.
        let groups = match self.sources.as_slice() {
            [(_, only)] => only,
            sources => &sources[weighted(sources.iter().map(|s| s.0), rng)].1,
        };
        let g = match groups.as_slice() {
            [only] => only,
            groups => &groups[rng.random_range(0..groups.len())],
        };
        g[rng.random_range(0..g.len())]
    }
}

/// An index drawn with probability proportional to its weight.
fn weighted(weights: impl Iterator<Item = f64> + Clone, rng: &mut ChaCha8Rng) -> usize {
    let total: f64 = weights.clone().sum();
    let mut u = rng.random_range(0.0..total.max(f64::MIN_POSITIVE));
    let mut last = 0;
    for (i, w) in weights.enumerate() {
        last = i;
        if u < w {
            return i;
        }
        u -= w;
    }
    last
}

/// The unlabeled windows grouped by training folder, weighted like the
/// labeled draws (`mix`; empty: every window alike).
#[derive(Debug, Clone)]
pub struct WindowSampler {
    sources: Vec<(f64, Vec<usize>)>,
}

impl WindowSampler {
    /// Windows of `len` frames of `data`.
    pub fn new(data: &Dataset, len: usize, mix: &[f64]) -> WindowSampler {
        let mut by_source: BTreeMap<u16, Vec<usize>> = BTreeMap::new();
        for w in data.windows(len) {
            by_source.entry(data.crops[w].source).or_default().push(w);
        }
        let sources = by_source
            .into_iter()
            .filter_map(|(s, ws)| {
                let w = if mix.is_empty() {
                    ws.len() as f64
                } else {
                    mix.get(s as usize).copied().unwrap_or(0.0)
                };
                (w > 0.0).then_some((w, ws))
            })
            .collect();
        WindowSampler { sources }
    }

    /// No windows (a run without the continuity loss).
    pub fn none() -> WindowSampler {
        WindowSampler {
            sources: Vec::new(),
        }
    }

    /// Whether there is no window.
    pub fn is_empty(&self) -> bool {
        self.sources.is_empty()
    }

    /// A window's first crop. Panics if [`is_empty`](Self::is_empty).
    pub fn draw(&self, rng: &mut ChaCha8Rng) -> usize {
        let ws = match self.sources.as_slice() {
            [(_, only)] => only,
            sources => &sources[weighted(sources.iter().map(|s| s.0), rng)].1,
        };
        ws[rng.random_range(0..ws.len())]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Share of `n` draws that land on each class of `labeled`.
    fn shares(labeled: &[(usize, Class)], balance: bool, n: usize) -> [f64; 3] {
        let s = LabeledSampler::new(labeled.to_vec(), balance);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut counts = [0usize; 3];
        for _ in 0..n {
            let i = s.draw(&mut rng);
            counts[labeled[i].1 as usize] += 1;
        }
        counts.map(|c| c as f64 / n as f64)
    }

    #[test]
    fn every_crop_of_a_class_is_drawn_and_draws_repeat_with_the_seed() {
        let labeled: Vec<(usize, Class)> = (0..12).map(|i| (i, 1 + (i % 3 == 0) as u8)).collect();
        let s = LabeledSampler::new(labeled, true);
        let draw = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            (0..400).map(|_| s.draw(&mut rng)).collect::<Vec<_>>()
        };
        let a = draw(3);
        assert_eq!(a, draw(3));
        assert_ne!(a, draw(4));
        let mut seen = a.clone();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen, (0..12).collect::<Vec<_>>());
        assert!(LabeledSampler::new(vec![], true).is_empty());
        assert!(LabeledSampler::new(vec![], false).is_empty());
    }

    #[test]
    fn a_mix_weighs_the_folders_whatever_their_sizes() {
        // Folder 0: 90 persons; folder 1: 9 persons and 1 car.
        let mut labeled: Vec<(usize, Class, u16)> = (0..90).map(|i| (i, 1, 0)).collect();
        labeled.extend((90..99).map(|i| (i, 1, 1)));
        labeled.push((99, 2, 1));
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 20_000;
        let share = |s: &LabeledSampler, rng: &mut ChaCha8Rng| {
            let draws: Vec<usize> = (0..n).map(|_| s.draw(rng)).collect();
            let f1 = draws.iter().filter(|&&i| i >= 90).count() as f64 / n as f64;
            let car = draws.iter().filter(|&&i| i == 99).count() as f64 / n as f64;
            (f1, car)
        };
        let (f1, car) = share(
            &LabeledSampler::with_mix(labeled.clone(), false, &[]),
            &mut rng,
        );
        assert!(
            (f1 - 0.1).abs() < 0.01 && (car - 0.01).abs() < 0.005,
            "{f1} {car}"
        );
        let (f1, car) = share(
            &LabeledSampler::with_mix(labeled.clone(), false, &[1.0, 1.0]),
            &mut rng,
        );
        assert!(
            (f1 - 0.5).abs() < 0.015 && (car - 0.05).abs() < 0.01,
            "{f1} {car}"
        );
        // Balanced within each folder: folder 1's car is half of its draws.
        let (f1, car) = share(
            &LabeledSampler::with_mix(labeled.clone(), true, &[1.0, 3.0]),
            &mut rng,
        );
        assert!(
            (f1 - 0.75).abs() < 0.015 && (car - 0.375).abs() < 0.015,
            "{f1} {car}"
        );
        // A zero weight leaves a folder out.
        let (f1, _) = share(
            &LabeledSampler::with_mix(labeled, false, &[0.0, 1.0]),
            &mut rng,
        );
        assert_eq!(f1, 1.0);
    }

    #[test]
    fn windows_are_drawn_by_folder_weight() {
        let mut data = Dataset::default();
        for (source, seqs) in [(0u16, 9u32), (1, 1)] {
            let mut d = Dataset::default();
            for s in 0..seqs {
                for f in 0..8 {
                    d.crops.push(crate::data::Crop {
                        pixels: Vec::new(),
                        theta: None,
                        class: 1,
                        sequence: s,
                        frame: f,
                        source: 0,
                        landmarks: None,
                        file: None,
                    });
                }
            }
            d.set_source(source);
            data.append(d);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let from_1 = |w: &WindowSampler, rng: &mut ChaCha8Rng| {
            (0..10_000)
                .filter(|_| data.crops[w.draw(rng)].source == 1)
                .count() as f64
                / 1e4
        };
        let plain = WindowSampler::new(&data, 8, &[]);
        assert!((from_1(&plain, &mut rng) - 0.1).abs() < 0.015);
        let mixed = WindowSampler::new(&data, 8, &[1.0, 1.0]);
        assert!((from_1(&mixed, &mut rng) - 0.5).abs() < 0.02);
        assert!(WindowSampler::new(&data, 9, &[]).is_empty());
    }

    #[test]
    fn balanced_draws_give_each_class_an_equal_share_and_plain_draws_follow_the_data() {
        // Crop i sits at index i: 90 persons, 10 cars.
        let labeled: Vec<(usize, Class)> =
            (0..100).map(|i| (i, if i < 90 { 1 } else { 2 })).collect();
        let plain = shares(&labeled, false, 20_000);
        assert!((plain[1] - 0.9).abs() < 0.01, "{plain:?}");
        let balanced = shares(&labeled, true, 20_000);
        assert!((balanced[1] - 0.5).abs() < 0.01, "{balanced:?}");
        assert!((balanced[2] - 0.5).abs() < 0.01, "{balanced:?}");
        assert_eq!(balanced[0], 0.0);
    }
}

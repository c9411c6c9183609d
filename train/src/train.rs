//! The semi-supervised training loop of the paper: every iteration one
//! shuffled labeled batch and one unlabeled sequence go through the network;
//! loss = MSE(labeled) + λ·continuity(sequence). Checkpoints (model and Adam
//! state) allow resuming; batches are a function of (seed, iteration), so a
//! resumed run sees the same data as an uninterrupted one.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::data::{push_tensor, Augment, Dataset};
use crate::loss::{self, Continuity};
use crate::net::HeadingNet;

pub use crate::sampler::{LabeledSampler, WindowSampler};

/// Training parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Width multiplier.
    pub alpha: f64,
    /// Iterations.
    pub iterations: u64,
    /// Labeled batch size.
    pub batch: usize,
    /// Unlabeled sequence length (0 = supervised only).
    pub sequence: usize,
    /// Weight λ of the continuity loss.
    pub lambda: f64,
    /// "triplet" (Eq. 6) or "similarity" (Eq. 2).
    pub continuity: String,
    /// α of Eq. 3 for the similarity loss.
    pub similarity_alpha: f64,
    /// Threshold of Eq. 2.
    pub similarity_threshold: f64,
    /// Peak learning rate (Adam), cosine-decayed to 5 % of it.
    pub lr: f64,
    /// Seed of initialisation and batch sampling.
    pub seed: u64,
    /// Validate every this many iterations (0 = never).
    pub validate_every: u64,
    /// Checkpoint every this many iterations (0 = only at the end).
    pub checkpoint_every: u64,
    /// Batch norm normalises by its running statistics in training too
    /// ([`HeadingNet::with_frozen_statistics`]): for fine-tuning.
    #[serde(default)]
    pub freeze_batch_norm: bool,
    /// Draw each labeled crop's class first, uniformly over the classes the
    /// data has, then a crop of that class ([`LabeledSampler`]): a class
    /// that is a small share of the data is seen as often as the others.
    #[serde(default)]
    pub balance_classes: bool,
    /// Weights the run starts from (fine-tuning), loaded by
    /// [`Trainer::new`] with [`load_weights`]: a burn model file or an
    /// exported `.onnx`; `None` starts from random weights. Recorded in the
    /// checkpoint, so the run says what it was fine-tuned from.
    #[serde(default)]
    pub init: Option<PathBuf>,
    /// Relative weights of the training folders (in `--data` order) for
    /// both the labeled draws and the unlabeled sequences; empty: every
    /// crop (and every window) alike, whatever its folder.
    #[serde(default)]
    pub mix: Vec<f64>,
    /// Augment as real footage needs ([`Augment::random_real`]: grey,
    /// blur, wider contrast).
    #[serde(default)]
    pub augment_real: bool,
    /// Jitter the crop as a detector's box would
    /// ([`Augment::with_box_jitter`]: shift, zoom, an occluding patch).
    #[serde(default)]
    pub augment_box: bool,
    /// The stem and the first this many of the 10 depthwise-separable
    /// blocks keep their initial weights ([`HeadingNet::with_frozen_layers`];
    /// 0: every layer trains). For fine-tuning from `init`.
    #[serde(default)]
    pub freeze_blocks: usize,
    /// Weight of the auxiliary loss on the pose teacher's body landmarks
    /// ([`crate::landmarks`]; 0: none): the mean squared error, in m², of a
    /// training-only linear layer on the pooled features, over the labeled
    /// crops of the batch that have landmarks.
    #[serde(default)]
    pub aux_landmarks: f64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            alpha: 0.25,
            iterations: 1000,
            batch: 16,
            sequence: 8,
            lambda: 0.1,
            continuity: "triplet".into(),
            similarity_alpha: 0.25,
            similarity_threshold: 0.05,
            lr: 2e-3,
            seed: 1,
            validate_every: 100,
            checkpoint_every: 250,
            freeze_batch_norm: false,
            balance_classes: false,
            init: None,
            mix: Vec::new(),
            augment_real: false,
            augment_box: false,
            freeze_blocks: 0,
            aux_landmarks: 0.0,
        }
    }
}

impl TrainConfig {
    /// The continuity loss selected.
    pub fn continuity_kind(&self) -> Result<Continuity, TrainError> {
        match self.continuity.as_str() {
            "triplet" => Ok(Continuity::Triplet),
            "similarity" => Ok(Continuity::Similarity {
                alpha: self.similarity_alpha,
                threshold: self.similarity_threshold,
            }),
            other => Err(TrainError::Config(format!(
                "continuity loss {other:?} is unknown: use \"triplet\" (Eq. 6) or \"similarity\" (Eq. 2)"
            ))),
        }
    }
}

/// Training failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Bad parameters or data.
    #[error("{0}")]
    Config(String),
    /// Checkpoint I/O.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// Fine-tuning from an exported ONNX model.
    #[error(transparent)]
    Import(#[from] crate::import::ImportError),
}

/// One point of the validation curve.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Iteration: 0 is the starting point of a run from `init` weights,
    /// validated before any training (its training losses are 0).
    pub iteration: u64,
    /// Training loss (labeled part) averaged since the previous point: the
    /// paper's per-sample ‖y − f(x)‖², twice the validation MSE's scale
    /// (a mean over both components, as [`crate::eval`] reports it).
    pub train_mse: f64,
    /// Continuity loss averaged since the previous point.
    pub train_continuity: f64,
    /// Auxiliary landmark loss (m², before its weight) averaged since the
    /// previous point; 0 without `aux_landmarks`.
    #[serde(default)]
    pub train_aux: f64,
    /// Validation metrics.
    pub val: crate::eval::Metrics,
}

/// State saved beside a checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CheckpointState {
    /// Iterations done.
    pub iteration: u64,
    /// The configuration.
    pub config: TrainConfig,
    /// Validation curve so far.
    pub curve: Vec<CurvePoint>,
    /// Wall-clock seconds so far.
    pub seconds: f64,
}

/// Files of the auxiliary head's checkpoint in `dir` (its weights and its
/// Adam state), beside [`checkpoint_paths`]'s.
pub fn aux_checkpoint_paths(dir: &Path) -> (PathBuf, PathBuf) {
    (dir.join("aux.bpk"), dir.join("aux-optimizer.bpk"))
}

/// Files of a checkpoint in `dir`.
pub fn checkpoint_paths(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    (
        dir.join("model.bpk"),
        dir.join("optimizer.bpk"),
        dir.join("state.json"),
    )
}

/// Batch of `indices` as a tensor plus its `(cos, sin)` targets.
fn batch(data: &Dataset, indices: &[usize], augs: &[Augment]) -> (Vec<f32>, Vec<f32>) {
    let mut x = Vec::with_capacity(indices.len() * hde_shm_types::CROP_TENSOR_LEN);
    let mut y = Vec::with_capacity(indices.len() * 2);
    for (&i, aug) in indices.iter().zip(augs) {
        let c = &data.crops[i];
        push_tensor(&mut x, &c.pixels, *aug);
        let t = aug.theta(c.theta.unwrap_or(0.0));
        y.push(t.cos());
        y.push(t.sin());
    }
    (x, y)
}

/// The landmark targets of `indices` (mirrored with the crop) and a 0/1
/// mask per crop: 0 where a crop has none (its target is zeros).
fn landmark_targets(data: &Dataset, indices: &[usize], augs: &[Augment]) -> (Vec<f32>, Vec<f32>) {
    let mut t = Vec::with_capacity(indices.len() * crate::landmarks::LEN);
    let mut mask = Vec::with_capacity(indices.len());
    for (&i, aug) in indices.iter().zip(augs) {
        let (l, m) = match &data.crops[i].landmarks {
            Some(l) if aug.flip => (crate::landmarks::mirrored(l), 1.0),
            Some(l) => (**l, 1.0),
            None => ([0.0; crate::landmarks::LEN], 0.0),
        };
        t.extend(l);
        mask.push(m);
    }
    (t, mask)
}

/// The training-only head of `--aux-landmarks`: pooled features → the 17
/// landmarks, with its own Adam state (the heading network's checkpoint
/// and its export stay as they are).
struct AuxHead {
    linear: Linear,
    optim: ModuleOptimizer,
}

fn to_tensor(x: Vec<f32>, n: usize, device: &Device) -> Tensor<4> {
    let s = hde_shm_types::CROP_SIZE;
    Tensor::<4>::from_data(TensorData::new(x, [n, 3, s, s]), device)
}

/// Everything a training run needs besides the data.
pub struct Trainer {
    /// The configuration.
    pub config: TrainConfig,
    /// The network (on an autodiff device).
    pub model: HeadingNet,
    optim: ModuleOptimizer,
    aux: Option<AuxHead>,
    device: Device,
    /// Iterations done.
    pub iteration: u64,
    /// Validation curve.
    pub curve: Vec<CurvePoint>,
    /// Seconds spent so far.
    pub seconds: f64,
}

/// `model` with the weights of `path`: a run folder (its `model.bpk`), a
/// burn model file, or an exported `.onnx` model (plain or mirror-averaged,
/// the weights are the same). `model` gives the width; a file of another
/// width is an error.
pub fn load_weights(model: HeadingNet, path: &Path) -> Result<HeadingNet, TrainError> {
    if path.is_dir() {
        load_weights(model, &checkpoint_paths(path).0)
    } else if path.extension().is_some_and(|e| e == "onnx") {
        Ok(crate::import::load_onnx_weights(model, path)?)
    } else {
        model
            .try_load_file(path)
            .map_err(|e| TrainError::Checkpoint {
                path: path.to_owned(),
                message: e.to_string(),
            })
    }
}

impl Trainer {
    /// A new run, or a resumed one if `checkpoint` holds a checkpoint. A new
    /// run starts from `config.init`'s weights if it names a file.
    pub fn new(config: TrainConfig, checkpoint: Option<&Path>) -> Result<Trainer, TrainError> {
        config.continuity_kind()?;
        if config.freeze_blocks > crate::net::BLOCKS.len() {
            return Err(TrainError::Config(format!(
                "freeze_blocks = {} but the network has {} blocks: give 0 to {} (--freeze-blocks)",
                config.freeze_blocks,
                crate::net::BLOCKS.len(),
                crate::net::BLOCKS.len()
            )));
        }
        if !(config.aux_landmarks.is_finite() && config.aux_landmarks >= 0.0) {
            return Err(TrainError::Config(format!(
                "aux_landmarks = {} is not a weight: give 0 (none) or more (--aux-landmarks)",
                config.aux_landmarks
            )));
        }
        if config.freeze_blocks > 0 && config.init.is_none() {
            return Err(TrainError::Config(
                "freeze_blocks keeps the first layers' initial weights, but there is no init: \
                 give --init MODEL (random layers would stay random)"
                    .into(),
            ));
        }
        let device = Device::default().autodiff();
        let ck = |p: &Path, e: String| TrainError::Checkpoint {
            path: p.to_owned(),
            message: e,
        };
        // burn flex keeps its RNG in one process-wide static (and burn's
        // autodiff its graph): one training per process is reproducible.
        device.seed(config.seed);
        let mut model = HeadingNet::new(config.alpha, &device);
        let mut optim = AdamConfig::new().init();
        if let Some(path) = &config.init {
            model = load_weights(model, path)?;
        }
        let mut state = None;
        if let Some(dir) = checkpoint {
            if let Some(st) = Self::checkpoint_state(dir)? {
                let (m, o, s) = checkpoint_paths(dir);
                if st.config.alpha != config.alpha {
                    return Err(ck(
                        &s,
                        format!(
                            "was trained with alpha {}, not {}",
                            st.config.alpha, config.alpha
                        ),
                    ));
                }
                if (st.config.aux_landmarks > 0.0) != (config.aux_landmarks > 0.0) {
                    return Err(ck(
                        &s,
                        format!(
                            "was trained with aux_landmarks {}, not {}: resume with the same \
                             --aux-landmarks, or start in a new folder",
                            st.config.aux_landmarks, config.aux_landmarks
                        ),
                    ));
                }
                model = model.try_load_file(&m).map_err(|e| ck(&m, e.to_string()))?;
                optim = optim.load(&o).map_err(|e| ck(&o, e.to_string()))?;
                state = Some(st);
            }
        }
        if config.freeze_batch_norm {
            model = model.with_frozen_statistics();
        }
        model = model.with_frozen_layers(config.freeze_blocks);
        let aux = if config.aux_landmarks > 0.0 {
            let linear = LinearConfig::new(
                crate::net::feature_channels(config.alpha),
                crate::landmarks::LEN,
            )
            .init(&device);
            let optim: ModuleOptimizer = AdamConfig::new().init();
            // A resumed run (there is a state) resumes the head too.
            match checkpoint.filter(|_| state.is_some()) {
                Some(dir) => {
                    let (m, o) = aux_checkpoint_paths(dir);
                    Some(AuxHead {
                        linear: linear
                            .try_load_file(&m)
                            .map_err(|e| ck(&m, e.to_string()))?,
                        optim: optim.load(&o).map_err(|e| ck(&o, e.to_string()))?,
                    })
                }
                None => Some(AuxHead { linear, optim }),
            }
        } else {
            None
        };
        Ok(Trainer {
            config,
            model,
            optim,
            aux,
            device,
            iteration: state.as_ref().map_or(0, |s| s.iteration),
            seconds: state.as_ref().map_or(0.0, |s| s.seconds),
            curve: state.map(|s| s.curve).unwrap_or_default(),
        })
    }

    /// The state saved beside the checkpoint in `dir`, if there is one.
    pub fn checkpoint_state(dir: &Path) -> Result<Option<CheckpointState>, TrainError> {
        let (_, _, s) = checkpoint_paths(dir);
        if !s.is_file() {
            return Ok(None);
        }
        let ck = |e: String| TrainError::Checkpoint {
            path: s.clone(),
            message: e,
        };
        let text = std::fs::read_to_string(&s).map_err(|e| ck(e.to_string()))?;
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| ck(e.to_string()))
    }

    /// Saves model, optimizer state and progress into `dir`.
    pub fn checkpoint(&self, dir: &Path) -> Result<(), TrainError> {
        let ck = |p: &Path, e: String| TrainError::Checkpoint {
            path: p.to_owned(),
            message: e,
        };
        // Written into a staging folder beside the checkpoint and renamed
        // into place (the state last), so a run killed while checkpointing
        // leaves the previous files whole, never a torn model.
        let staging = dir.join(".checkpoint-staging");
        std::fs::create_dir_all(&staging).map_err(|e| ck(&staging, e.to_string()))?;
        let (m, o, s) = checkpoint_paths(&staging);
        self.model
            .clone()
            .save_file(&m)
            .map_err(|e| ck(&m, e.to_string()))?;
        self.optim.save(&o).map_err(|e| ck(&o, e.to_string()))?;
        let mut moves = Vec::new();
        if let Some(aux) = &self.aux {
            let (am, ao) = aux_checkpoint_paths(&staging);
            aux.linear
                .clone()
                .save_file(&am)
                .map_err(|e| ck(&am, e.to_string()))?;
            aux.optim.save(&ao).map_err(|e| ck(&ao, e.to_string()))?;
            let (dm, dop) = aux_checkpoint_paths(dir);
            moves.extend([(am, dm), (ao, dop)]);
        }
        let state = CheckpointState {
            iteration: self.iteration,
            config: self.config.clone(),
            curve: self.curve.clone(),
            seconds: self.seconds,
        };
        let text = serde_json::to_string_pretty(&state).map_err(|e| ck(&s, e.to_string()))?;
        std::fs::write(&s, text).map_err(|e| ck(&s, e.to_string()))?;
        let (dm, dop, ds) = checkpoint_paths(dir);
        moves.extend([(m, dm), (o, dop), (s, ds)]);
        for (from, to) in moves {
            std::fs::rename(&from, &to).map_err(|e| ck(&to, e.to_string()))?;
        }
        std::fs::remove_dir(&staging).map_err(|e| ck(&staging, e.to_string()))
    }

    fn lr(&self, it: u64) -> f64 {
        let warmup = 50.min(self.config.iterations / 10).max(1);
        let peak = self.config.lr;
        if it < warmup {
            return peak * (it + 1) as f64 / warmup as f64;
        }
        let p = (it - warmup) as f64 / (self.config.iterations - warmup).max(1) as f64;
        peak * (0.05 + 0.95 * 0.5 * (1.0 + (std::f64::consts::PI * p.min(1.0)).cos()))
    }

    /// One iteration's crops and augmentations: `batch` labeled crops, then
    /// (with the continuity loss) one window of `sequence` frames under one
    /// augmentation, so that it stays continuous.
    fn draw(
        &self,
        rng: &mut ChaCha8Rng,
        labeled: &LabeledSampler,
        windows: &WindowSampler,
    ) -> (Vec<usize>, Vec<Augment>) {
        let mut all: Vec<usize> = (0..self.config.batch).map(|_| labeled.draw(rng)).collect();
        let photometric = if self.config.augment_real {
            Augment::random_real
        } else {
            Augment::random
        };
        let boxes = self.config.augment_box;
        let augment = |rng: &mut ChaCha8Rng| {
            let a = photometric(rng);
            if boxes {
                a.with_box_jitter(rng)
            } else {
                a
            }
        };
        let mut augs: Vec<Augment> = (0..all.len()).map(|_| augment(rng)).collect();
        if !windows.is_empty() {
            let start = windows.draw(rng);
            let a = augment(rng);
            let len = self.config.sequence;
            all.extend(start..start + len);
            augs.extend(std::iter::repeat_n(a, len));
        }
        (all, augs)
    }

    /// One optimiser step of the network (and of the auxiliary head, whose
    /// gradients are taken out of the same backward pass first).
    fn update(&mut self, loss: Tensor<1>, lr: f64) {
        let mut grads = loss.backward();
        if let Some(aux) = self.aux.take() {
            let g = GradientsParams::from_module(&mut grads, &aux.linear);
            let mut optim = aux.optim;
            let linear = optim.step(lr, aux.linear, g);
            self.aux = Some(AuxHead { linear, optim });
        }
        let grads = GradientsParams::from_grads(grads, &self.model);
        self.model = self.optim.step(lr, self.model.clone(), grads);
    }

    /// `loss` plus the weighted auxiliary landmark loss of the labeled
    /// crops (the batch's first rows of `features`), and that loss's value:
    /// the squared error per number, averaged over the crops that have
    /// landmarks (0 when none has). `loss` and 0 without the head.
    fn with_aux_loss(
        &self,
        loss: Tensor<1>,
        features: Tensor<2>,
        data: &Dataset,
        all: &[usize],
        augs: &[Augment],
    ) -> (Tensor<1>, f64) {
        let Some(aux) = &self.aux else {
            return (loss, 0.0);
        };
        let nl = self.config.batch;
        let len = crate::landmarks::LEN;
        let (t, mask) = landmark_targets(data, &all[..nl], &augs[..nl]);
        let have = mask.iter().sum::<f32>().max(1.0);
        let target = Tensor::<2>::from_data(TensorData::new(t, [nl, len]), &self.device);
        let mask = Tensor::<2>::from_data(TensorData::new(mask, [nl, 1]), &self.device);
        let diff = aux.linear.forward(features.narrow(0, 0, nl)) - target;
        let l_a = (diff.clone() * diff * mask)
            .sum()
            .div_scalar(have * len as f32);
        let v = l_a.clone().into_scalar::<f32>() as f64;
        (loss + l_a.mul_scalar(self.config.aux_landmarks), v)
    }

    /// Runs iterations until `config.iterations`, validating on `val` and
    /// checkpointing into `checkpoint_dir`; `on_step(iteration, mse,
    /// continuity)` reports progress.
    pub fn run(
        &mut self,
        data: &Dataset,
        val: &Dataset,
        checkpoint_dir: Option<&Path>,
        mut on_step: impl FnMut(u64, f64, f64),
        mut on_validate: impl FnMut(&CurvePoint),
    ) -> Result<(), TrainError> {
        let labeled = LabeledSampler::with_mix(
            data.labeled()
                .into_iter()
                .map(|i| (i, data.crops[i].class, data.crops[i].source))
                .collect(),
            self.config.balance_classes,
            &self.config.mix,
        );
        if labeled.is_empty() {
            return Err(TrainError::Config(
                "the training data has no labeled crop".into(),
            ));
        }
        let seq_len = self.config.sequence;
        let windows = if seq_len >= 3 && self.config.lambda > 0.0 {
            WindowSampler::new(data, seq_len, &self.config.mix)
        } else {
            WindowSampler::none()
        };
        if seq_len >= 3 && self.config.lambda > 0.0 && windows.is_empty() {
            return Err(TrainError::Config(format!(
                "no sequence of {seq_len} consecutive frames in the data"
            )));
        }
        let kind = self.config.continuity_kind()?;
        if self.iteration == 0
            && self.curve.is_empty()
            && self.config.init.is_some()
            && self.config.validate_every > 0
        {
            // A fine-tuning curve starts where its initial weights stand.
            let p = CurvePoint {
                iteration: 0,
                train_mse: 0.0,
                train_continuity: 0.0,
                train_aux: 0.0,
                val: crate::eval::evaluate_burn(&self.model.valid(), val, &Device::default()),
            };
            on_validate(&p);
            self.curve.push(p);
        }
        let (mut acc_mse, mut acc_cont, mut acc_n) = (0.0, 0.0, 0u64);
        let mut acc_aux = 0.0;
        let started = Instant::now();
        let seconds0 = self.seconds;
        while self.iteration < self.config.iterations {
            let it = self.iteration;
            let mut rng = ChaCha8Rng::seed_from_u64(
                self.config.seed ^ it.wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let (all, augs) = self.draw(&mut rng, &labeled, &windows);
            let (x, y) = batch(data, &all, &augs);
            let n = all.len();
            let nl = self.config.batch;
            let features = self.model.features(to_tensor(x, n, &self.device));
            let out = self.model.heading(features.clone());
            let target = Tensor::<2>::from_data(
                TensorData::new(y[..nl * 2].to_vec(), [nl, 2]),
                &self.device,
            );
            let l_mse = loss::mse(out.clone().narrow(0, 0, nl), target);
            let mse_v: f64 = l_mse.clone().into_scalar::<f32>() as f64;
            let (loss, cont_v) = if windows.is_empty() {
                (l_mse, 0.0)
            } else {
                let l_u = loss::continuity(out.narrow(0, nl, seq_len), kind, &self.device);
                let v = l_u.clone().into_scalar::<f32>() as f64;
                (l_mse + l_u.mul_scalar(self.config.lambda), v)
            };
            let (loss, aux_v) = self.with_aux_loss(loss, features, data, &all, &augs);
            self.update(loss, self.lr(it));
            acc_aux += aux_v;
            self.iteration += 1;
            self.seconds = seconds0 + started.elapsed().as_secs_f64();
            acc_mse += mse_v;
            acc_cont += cont_v;
            acc_n += 1;
            on_step(self.iteration, mse_v, cont_v);
            let last = self.iteration == self.config.iterations;
            let ve = self.config.validate_every;
            if (ve > 0 && self.iteration.is_multiple_of(ve)) || last {
                let metrics =
                    crate::eval::evaluate_burn(&self.model.valid(), val, &Device::default());
                let p = CurvePoint {
                    iteration: self.iteration,
                    train_mse: acc_mse / acc_n.max(1) as f64,
                    train_continuity: acc_cont / acc_n.max(1) as f64,
                    train_aux: acc_aux / acc_n.max(1) as f64,
                    val: metrics,
                };
                on_validate(&p);
                self.curve.push(p);
                (acc_mse, acc_cont, acc_n, acc_aux) = (0.0, 0.0, 0, 0.0);
            }
            let ce = self.config.checkpoint_every;
            if let Some(dir) = checkpoint_dir {
                if (ce > 0 && self.iteration.is_multiple_of(ce)) || last {
                    self.checkpoint(dir)?;
                }
            }
        }
        Ok(())
    }
}

//! Export equivalence (ONNX Runtime vs burn on random inputs) and a smoke
//! training run with checkpoint/resume. Needs the ONNX Runtime library that
//! `make setup` fetches.

// Test code: a panic is the failure report.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use hde_shm_types::CROP_TENSOR_LEN;
use hde_train::data::{Dataset, SyntheticSpec};
use hde_train::export::Graph;
use hde_train::net::HeadingNet;
use hde_train::train::{TrainConfig, Trainer};
use rand::{Rng, SeedableRng};

fn ort() -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../.deps/onnxruntime")
        .join(hde_model::paths::ORT_LIBRARY);
    hde_model::paths::ort_library(Some(&p), "").expect("ONNX Runtime library: run `make setup`")
}

/// burn keeps process-wide state (flex's RNG, autodiff's graph): tests that
/// train or seed run one at a time, so each is reproducible.
fn burn_lock() -> MutexGuard<'static, ()> {
    static BURN: Mutex<()> = Mutex::new(());
    BURN.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hde-train-test-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A fresh network whose batch-norm running statistics were moved away from
/// their identity start by a few training-mode forward passes, so export and
/// import are checked with non-trivial normalisation.
fn model_with_statistics(seed: u64) -> HeadingNet {
    let train_device = Device::default().autodiff();
    train_device.seed(seed);
    let model = HeadingNet::new(0.25, &train_device);
    for k in 0..3 {
        let x: Vec<f32> = (0..2 * CROP_TENSOR_LEN)
            .map(|i| ((i * 7 + k) % 13) as f32 / 6.5 - 1.0)
            .collect();
        let _ = model.forward(Tensor::<4>::from_data(
            TensorData::new(x, [2, 3, 192, 192]),
            &train_device,
        ));
    }
    model
}

/// `model` exported as `graph` into a fresh temporary folder `tag`:
/// (folder, file).
fn exported(model: &HeadingNet, graph: Graph, tag: &str) -> (PathBuf, PathBuf) {
    let dir = tmp(tag);
    let path = dir.join("m.onnx");
    hde_train::export::export(model, graph, &path).expect("export");
    (dir, path)
}

/// A pseudo-random normalised crop, values in [−1, 1).
fn random_crop(rng: &mut rand_chacha::ChaCha8Rng) -> Vec<f32> {
    (0..CROP_TENSOR_LEN)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect()
}

/// `forward` (of a network in inference mode) on the single crop `x`.
fn burn_output(forward: impl Fn(Tensor<4>) -> Tensor<2>, x: &[f32]) -> Vec<f32> {
    let input = Tensor::<4>::from_data(
        TensorData::new(x.to_vec(), [1, 3, 192, 192]),
        &Device::default(),
    );
    forward(input).into_data().try_to_vec().unwrap()
}

/// The network's output on a deterministic pseudo-random crop.
fn output(model: &HeadingNet, seed: u64) -> Vec<f32> {
    let x = random_crop(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
    let valid = model.valid();
    burn_output(|t| valid.forward(t), &x)
}

#[test]
fn onnx_weights_load_back_exactly_and_fine_tuning_starts_from_them() {
    let _burn = burn_lock();
    let model = model_with_statistics(21);
    let (dir, path) = exported(&model, Graph::Plain, "import");
    let fresh = HeadingNet::new(0.25, &Device::default().autodiff());
    assert_ne!(output(&fresh, 4), output(&model, 4), "a fresh net differs");
    let loaded = hde_train::import::load_onnx_weights(fresh, &path).expect("import");
    assert_eq!(output(&loaded, 4), output(&model, 4));
    assert_eq!(output(&loaded, 5), output(&model, 5));

    // A trainer initialised from the .onnx file starts from those weights.
    let from_onnx = TrainConfig {
        init: Some(path.clone()),
        ..smoke_config(1)
    };
    let t = Trainer::new(from_onnx, None).unwrap();
    assert_eq!(output(&t.model, 4), output(&model, 4));

    // Another width does not fit, and says which tensor.
    let wide = HeadingNet::new(0.5, &Device::default().autodiff());
    let err = hde_train::import::load_onnx_weights(wide, &path).unwrap_err();
    assert!(
        matches!(err, hde_train::import::ImportError::Mismatch { ref name, .. } if name == "stem.conv.weight"),
        "{err}"
    );
    // Not ONNX at all.
    let junk = dir.join("junk.onnx");
    std::fs::write(&junk, b"\x08\x07not a model").unwrap();
    let fresh = HeadingNet::new(0.25, &Device::default().autodiff());
    let err = hde_train::import::load_onnx_weights(fresh, &junk).unwrap_err();
    assert!(
        matches!(
            err,
            hde_train::import::ImportError::NotOnnx { .. }
                | hde_train::import::ImportError::Missing { .. }
        ),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A float parameter of `model` by module path, as values.
fn parameter(model: &HeadingNet, name: &str) -> Vec<f32> {
    struct Find<'a> {
        want: &'a str,
        path: Vec<String>,
        found: Option<Vec<f32>>,
    }
    impl burn::module::ModuleVisitor for Find<'_> {
        fn enter_module(&mut self, name: &str, _container_type: &str) {
            self.path.push(name.to_owned());
        }
        fn exit_module(&mut self, _name: &str, _container_type: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            if self.path.join(".") == self.want {
                self.found = Some(param.val().into_data().try_to_vec().unwrap());
            }
        }
    }
    let mut find = Find {
        want: name,
        path: Vec::new(),
        found: None,
    };
    model.visit(&mut find);
    find.found.unwrap_or_else(|| panic!("no parameter {name}"))
}

#[test]
fn a_widened_model_computes_the_narrow_function_and_its_copies_part_in_training() {
    use rand::SeedableRng;
    let _burn = burn_lock();
    let narrow = model_with_statistics(31);
    let (dir, path) = exported(&narrow, Graph::Plain, "widen");
    let widening = || hde_train::import::Widening {
        noise: 0.1,
        rng: rand_chacha::ChaCha8Rng::seed_from_u64(3),
    };
    let fresh = HeadingNet::new(0.5, &Device::default().autodiff());
    let wide = hde_train::import::load_onnx_weights_widened(fresh, &path, widening()).unwrap();
    for seed in [4, 5] {
        let (n, w) = (output(&narrow, seed), output(&wide, seed));
        assert!(max_diff(&n, &w) < 1e-4, "narrow {n:?}, widened {w:?}");
    }
    // α = 0.25 → 0.5 doubles every channel: a depthwise kernel's copies
    // (channels c and c + 64 of block 9) start equal…
    let name = "blocks.9.depthwise.conv.weight";
    let k = parameter(&wide, name);
    let half = k.len() / 2;
    assert_eq!(k[..half], k[half..]);
    // …and part after two training iterations from the widened export,
    // because the zero-sum noise downstream gives them unequal gradients.
    let wide_path = dir.join("wide.onnx");
    hde_train::export::export(&wide, Graph::Plain, &wide_path).expect("export");
    let config = TrainConfig {
        init: Some(wide_path.clone()),
        alpha: 0.5,
        ..smoke_config(2)
    };
    let mut t = Trainer::new(config, None).unwrap();
    assert!(max_diff(&output(&t.model, 4), &output(&narrow, 4)) < 1e-4);
    t.run(&tiny_data(100), &tiny_data(200), None, |_, _, _| {}, |_| {})
        .unwrap();
    let k = parameter(&t.model, name);
    let parted = max_diff(&k[..half], &k[half..]);
    assert!(parted > 1e-6, "copies still equal ({parted})");

    // A model that is not a whole fraction of the width is refused, naming
    // the tensor; so is a narrower target.
    let fresh = HeadingNet::new(0.4, &Device::default().autodiff());
    let err = hde_train::import::load_onnx_weights_widened(fresh, &path, widening()).unwrap_err();
    assert!(
        matches!(err, hde_train::import::ImportError::Mismatch { ref name, .. } if name == "stem.conv.weight"),
        "{err}"
    );
    let fresh = HeadingNet::new(0.25, &Device::default().autodiff());
    let err =
        hde_train::import::load_onnx_weights_widened(fresh, &wide_path, widening()).unwrap_err();
    assert!(
        matches!(err, hde_train::import::ImportError::Mismatch { ref name, .. } if name == "stem.conv.weight"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn exported_model_matches_burn_within_1e_4() {
    let _burn = burn_lock();
    let device = Device::default();
    device.seed(11);
    let model = model_with_statistics(11);
    let (dir, path) = exported(&model, Graph::Plain, "export");
    let mut onnx = hde_model::heading::HeadingModel::load(&ort(), &path, 1)
        .expect("exported model honours the contract");
    let valid = model.valid();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut worst = 0f32;
    for _ in 0..3 {
        let x = random_crop(&mut rng);
        let ours = burn_output(|t| valid.forward(t), &x);
        let theirs = onnx.run(&x).unwrap();
        for k in 0..2 {
            worst = worst.max((ours[k] - theirs[k]).abs());
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(worst < 1e-4, "ONNX Runtime differs from burn by {worst}");
}

/// `x` (`[3, 192, 192]`) mirrored left–right.
fn mirrored(x: &[f32]) -> Vec<f32> {
    let s = 192;
    let mut out = vec![0f32; x.len()];
    for row in 0..3 * s {
        for col in 0..s {
            out[row * s + col] = x[row * s + s - 1 - col];
        }
    }
    out
}

#[test]
fn mirror_averaged_export_matches_burn_is_mirror_equivariant_and_loads_back() {
    let _burn = burn_lock();
    let model = model_with_statistics(12);
    let (dir, path) = exported(&model, Graph::MirrorAveraged, "mirror");
    let mut onnx = hde_model::heading::HeadingModel::load(&ort(), &path, 1)
        .expect("a mirror-averaged model honours the contract");
    let valid = model.valid();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    let (mut worst_burn, mut worst_mirror, mut plain_vs_averaged) = (0f32, 0f32, 0f32);
    for _ in 0..3 {
        let x = random_crop(&mut rng);
        let ours = burn_output(|t| valid.forward_mirror_averaged(t), &x);
        let plain = burn_output(|t| valid.forward(t), &x);
        let theirs = onnx.run(&x).unwrap();
        let of_mirror = onnx.run(&mirrored(&x)).unwrap();
        for k in 0..2 {
            worst_burn = worst_burn.max((ours[k] - theirs[k]).abs());
            plain_vs_averaged = plain_vs_averaged.max((plain[k] - ours[k]).abs());
        }
        // The mirror image shows π − θ: (c, s) → (−c, s).
        worst_mirror = worst_mirror
            .max((of_mirror[0] + theirs[0]).abs())
            .max((of_mirror[1] - theirs[1]).abs());
    }
    assert!(
        worst_burn < 1e-4,
        "ONNX Runtime differs from burn by {worst_burn}"
    );
    assert!(
        worst_mirror < 1e-5,
        "not mirror-equivariant by {worst_mirror}"
    );
    assert!(
        plain_vs_averaged > 1e-3,
        "averaging changed nothing ({plain_vs_averaged}): the graph is not the averaged one"
    );

    // Fine-tuning from such a file finds every weight once.
    let fresh = HeadingNet::new(0.25, &Device::default().autodiff());
    let loaded = hde_train::import::load_onnx_weights(fresh, &path).expect("import");
    assert_eq!(output(&loaded, 4), output(&model, 4));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Largest absolute difference of two outputs.
fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Two fixed pseudo-random crops.
fn two_crops(device: &Device) -> Tensor<4> {
    let x: Vec<f32> = (0..2 * CROP_TENSOR_LEN)
        .map(|i| ((i * 5 + 3) % 17) as f32 / 8.5 - 1.0)
        .collect();
    Tensor::<4>::from_data(TensorData::new(x, [2, 3, 192, 192]), device)
}

/// The network's outputs on two fixed crops, in a training-mode forward
/// pass (on the autodiff device, so batch norm may use batch statistics).
fn training_forward(model: &HeadingNet) -> Vec<f32> {
    model
        .forward(two_crops(&Device::default().autodiff()))
        .into_data()
        .try_to_vec()
        .unwrap()
}

/// The same, in inference mode.
fn inference_forward(model: &HeadingNet) -> Vec<f32> {
    model
        .valid()
        .forward(two_crops(&Device::default()))
        .into_data()
        .try_to_vec()
        .unwrap()
}

#[test]
fn fine_tuning_with_frozen_batch_norm_trains_the_network_it_exports() {
    let _burn = burn_lock();
    let model = model_with_statistics(13);
    // Unfrozen, a training-mode pass normalises by the batch's statistics.
    assert!(max_diff(&training_forward(&model), &inference_forward(&model)) > 1e-3);
    let frozen = model.with_frozen_statistics();
    assert!(max_diff(&training_forward(&frozen), &inference_forward(&frozen)) < 1e-5);

    // Through the trainer: the weights move, the statistics do not.
    let dir = tmp("frozen");
    let init = dir.join("init.onnx");
    hde_train::export::export(&frozen, Graph::Plain, &init).unwrap();
    let config = TrainConfig {
        freeze_batch_norm: true,
        init: Some(init),
        validate_every: 3,
        ..smoke_config(3)
    };
    let mut t = Trainer::new(config, None).unwrap();
    let before = inference_forward(&t.model);
    let val = tiny_data(200);
    let start = hde_train::eval::evaluate_burn(&t.model.valid(), &val, &Device::default());
    t.run(&tiny_data(100), &val, None, |_, _, _| {}, |_| {})
        .unwrap();
    let after = inference_forward(&t.model);
    // A run from initial weights is validated before it trains, then as set.
    let points: Vec<u64> = t.curve.iter().map(|p| p.iteration).collect();
    assert_eq!(points, [0, 3]);
    assert_eq!(t.curve[0].val.all.mse, start.all.mse, "the starting point");
    assert_ne!(t.curve[1].val.all.mse, start.all.mse);
    assert!(max_diff(&before, &after) > 1e-4, "the weights trained");
    assert!(
        max_diff(&training_forward(&t.model), &after) < 1e-5,
        "still frozen after training"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn frozen_blocks_keep_their_initial_weights_and_the_rest_trains() {
    let _burn = burn_lock();
    let model = model_with_statistics(17);
    let dir = tmp("freeze-blocks");
    let init = dir.join("init.onnx");
    hde_train::export::export(&model, Graph::Plain, &init).unwrap();
    let config = TrainConfig {
        freeze_blocks: 4,
        init: Some(init.clone()),
        ..smoke_config(3)
    };
    let mut t = Trainer::new(config, None).unwrap();
    let kept = [
        "stem.conv.weight",
        "blocks.0.depthwise.conv.weight",
        "blocks.3.pointwise.bn.gamma",
    ];
    let trained = [
        "blocks.4.depthwise.conv.weight",
        "head.conv.weight",
        "fc.weight",
    ];
    let before: Vec<Vec<f32>> = kept
        .iter()
        .chain(&trained)
        .map(|n| parameter(&t.model, n))
        .collect();
    t.run(&tiny_data(100), &tiny_data(200), None, |_, _, _| {}, |_| {})
        .unwrap();
    for (name, was) in kept.iter().chain(&trained).zip(&before) {
        let moved = max_diff(&parameter(&t.model, name), was);
        if kept.contains(name) {
            assert_eq!(moved, 0.0, "{name} moved by {moved}");
        } else {
            assert!(moved > 1e-6, "{name} did not train");
        }
    }
    // More blocks than the network has, or nothing to keep, is refused.
    for (blocks, init, word) in [(11, Some(init.clone()), "10 blocks"), (2, None, "--init")] {
        let config = TrainConfig {
            freeze_blocks: blocks,
            init,
            ..smoke_config(1)
        };
        let err = Trainer::new(config, None).err().expect("refused");
        assert!(err.to_string().contains(word), "{err}");
    }
    // 0 keeps nothing: the stem trains too.
    let config = TrainConfig {
        init: Some(init),
        ..smoke_config(1)
    };
    let mut t = Trainer::new(config, None).unwrap();
    let stem = parameter(&t.model, "stem.conv.weight");
    t.run(&tiny_data(100), &tiny_data(200), None, |_, _, _| {}, |_| {})
        .unwrap();
    assert!(max_diff(&parameter(&t.model, "stem.conv.weight"), &stem) > 1e-6);
    std::fs::remove_dir_all(&dir).unwrap();
}

fn tiny_data(seed: u64) -> Dataset {
    Dataset::synthetic(
        &SyntheticSpec {
            seed,
            sequences: 2,
            frames: 8,
            width: 240,
            height: 180,
            ..SyntheticSpec::default()
        },
        |_| {},
    )
    .unwrap()
}

fn smoke_config(iterations: u64) -> TrainConfig {
    TrainConfig {
        iterations,
        batch: 2,
        sequence: 4,
        validate_every: 0,
        checkpoint_every: 2,
        seed: 5,
        ..TrainConfig::default()
    }
}

/// `tiny_data` with made-up landmarks (a function of the label) on every
/// labelled crop.
fn tiny_data_with_landmarks(seed: u64) -> Dataset {
    let mut d = tiny_data(seed);
    for c in &mut d.crops {
        if let Some(t) = c.theta {
            c.landmarks = Some(Box::new(std::array::from_fn(|i| {
                0.3 * (t + i as f32).cos()
            })));
        }
    }
    d
}

fn run_losses(t: &mut Trainer, data: &Dataset, dir: Option<&std::path::Path>) -> Vec<f64> {
    let mut losses = Vec::new();
    t.run(data, &tiny_data(200), dir, |_, m, _| losses.push(m), |_| {})
        .unwrap();
    losses
}

#[test]
fn the_landmark_head_trains_the_network_checkpoints_and_resumes() {
    let _burn = burn_lock();
    let data = tiny_data_with_landmarks(100);
    let aux = |iterations| TrainConfig {
        aux_landmarks: 5.0,
        ..smoke_config(iterations)
    };
    let dir_a = tmp("aux-a");
    let mut a = Trainer::new(aux(4), Some(&dir_a)).unwrap();
    let losses_a = run_losses(&mut a, &data, Some(&dir_a));
    let point = &a.curve[0];
    assert!(
        point.train_aux > 0.0 && point.train_aux.is_finite(),
        "{point:?}"
    );
    let mut files: Vec<String> = std::fs::read_dir(&dir_a)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(
        files,
        [
            "aux-optimizer.bpk",
            "aux.bpk",
            "model.bpk",
            "optimizer.bpk",
            "state.json"
        ]
    );

    // Its gradient reaches the network: without it the same seed trains
    // another network (the first step, before any update, is the same).
    let mut plain = Trainer::new(smoke_config(4), None).unwrap();
    let losses_plain = run_losses(&mut plain, &data, None);
    assert!((losses_a[0] - losses_plain[0]).abs() < 1e-6);
    assert!(
        losses_a[1..]
            .iter()
            .zip(&losses_plain[1..])
            .any(|(x, y)| (x - y).abs() > 1e-6),
        "{losses_a:?} vs {losses_plain:?}"
    );

    // Interrupted after 2 and resumed: the head and its Adam state come
    // back, so the losses are the uninterrupted run's.
    let dir_b = tmp("aux-b");
    let mut b = Trainer::new(aux(2), Some(&dir_b)).unwrap();
    let mut losses_b = run_losses(&mut b, &data, Some(&dir_b));
    let mut b = Trainer::new(aux(4), Some(&dir_b)).unwrap();
    assert_eq!(b.iteration, 2);
    losses_b.extend(run_losses(&mut b, &data, Some(&dir_b)));
    for (x, y) in losses_a.iter().zip(&losses_b) {
        assert!((x - y).abs() < 1e-4, "{losses_a:?} vs {losses_b:?}");
    }

    // Resuming without the head, or a weight that is not one, is refused.
    let err = Trainer::new(smoke_config(6), Some(&dir_b))
        .err()
        .expect("refused");
    assert!(err.to_string().contains("--aux-landmarks"), "{err}");
    for w in [-1.0, f64::NAN] {
        let config = TrainConfig {
            aux_landmarks: w,
            ..smoke_config(1)
        };
        let err = Trainer::new(config, None).err().expect("refused");
        assert!(err.to_string().contains("--aux-landmarks"), "{err}");
    }
    std::fs::remove_dir_all(&dir_a).unwrap();
    std::fs::remove_dir_all(&dir_b).unwrap();
}

#[test]
fn smoke_training_is_reproducible_and_resumes_where_it_stopped() {
    let _burn = burn_lock();
    let data = tiny_data(100);
    let val = tiny_data(200);
    let mut losses_a = Vec::new();
    let dir_a = tmp("a");
    let mut a = Trainer::new(smoke_config(4), Some(&dir_a)).unwrap();
    a.run(
        &data,
        &val,
        Some(&dir_a),
        |_, m, c| losses_a.push((m, c)),
        |_| {},
    )
    .unwrap();
    assert_eq!(a.iteration, 4);
    assert!(
        losses_a
            .iter()
            .all(|(m, c)| m.is_finite() && c.is_finite() && *m >= 0.0 && *c >= 0.0),
        "{losses_a:?}"
    );
    assert_eq!(a.curve.len(), 1, "validation at the last iteration");
    let val_metrics = &a.curve[0].val.all;
    assert_eq!(val_metrics.n, val.labeled().len());
    assert!((0.0..=1.0).contains(&val_metrics.acc_22_5));

    // Same seed, interrupted after 2 iterations and resumed: same losses.
    let dir_b = tmp("b");
    let mut losses_b = Vec::new();
    let mut b = Trainer::new(smoke_config(2), Some(&dir_b)).unwrap();
    b.run(
        &data,
        &val,
        Some(&dir_b),
        |_, m, c| losses_b.push((m, c)),
        |_| {},
    )
    .unwrap();
    // The checkpoint is renamed into place: nothing staged is left over.
    let mut files: Vec<String> = std::fs::read_dir(&dir_b)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(files, ["model.bpk", "optimizer.bpk", "state.json"]);
    let mut b = Trainer::new(smoke_config(4), Some(&dir_b)).unwrap();
    assert_eq!(b.iteration, 2, "resumed from the checkpoint");
    b.run(
        &data,
        &val,
        Some(&dir_b),
        |_, m, c| losses_b.push((m, c)),
        |_| {},
    )
    .unwrap();
    for (x, y) in losses_a.iter().zip(&losses_b) {
        assert!(
            (x.0 - y.0).abs() < 1e-4 && (x.1 - y.1).abs() < 1e-4,
            "{losses_a:?} vs {losses_b:?}"
        );
    }
    // The run exports a contract-honouring model.
    let onnx = dir_a.join("model.onnx");
    hde_train::export::export(&a.model, Graph::Plain, &onnx).unwrap();
    let m = hde_train::eval::evaluate_onnx(&ort(), &onnx, &val).unwrap();
    assert_eq!(m.all.n, val.labeled().len());
    std::fs::remove_dir_all(&dir_a).unwrap();
    std::fs::remove_dir_all(&dir_b).unwrap();
}

#[test]
fn label_efficiency_runs_resume_from_the_work_folder_and_refuse_other_settings() {
    use hde_train::experiment::{label_efficiency, run_id, Execution};
    let _burn = burn_lock();
    let data = tiny_data(100);
    let val = tiny_data(200);
    let base = TrainConfig {
        iterations: 3,
        validate_every: 0,
        ..smoke_config(3)
    };
    let work = tmp("experiment");
    // One job's share of a parallel experiment: only the named run.
    let job = Execution {
        work: Some(work.clone()),
        checkpoint_every: 1,
        only: Some(vec![run_id(1.0, true)]),
    };
    let mut steps = 0;
    let mine = label_efficiency(
        &data,
        &val,
        &base,
        &[1.0, 0.5],
        &job,
        |_| {},
        |n| steps += n,
    )
    .expect("one job");
    assert_eq!(mine.len(), 1);
    assert!(mine[0].semi && mine[0].fraction == 1.0);
    assert_eq!(steps, 3);

    // The whole experiment: that run is read back (not trained again: the
    // same seconds), the other three are trained, in the plan's order.
    let all_runs = Execution {
        only: None,
        ..job.clone()
    };
    let mut steps = 0;
    let all = label_efficiency(
        &data,
        &val,
        &base,
        &[1.0, 0.5],
        &all_runs,
        |_| {},
        |n| steps += n,
    )
    .expect("whole experiment");
    let order: Vec<(f64, bool)> = all.iter().map(|r| (r.fraction, r.semi)).collect();
    assert_eq!(
        order,
        [(1.0, false), (1.0, true), (0.5, false), (0.5, true)]
    );
    assert_eq!(
        steps, 12,
        "every run's iterations are counted, read back or not"
    );
    assert_eq!(all[1].seconds, mine[0].seconds, "read back, not retrained");
    let last = |r: &hde_train::experiment::Run| r.curve.last().expect("validated").val.all.mse;
    assert_eq!(last(&all[1]), last(&mine[0]));
    assert!(all[2].labels < all[0].labels, "half the labels kept");
    assert_eq!(all[0].labels, data.labeled().len());

    // Trained in memory, the same run gives the same result: checkpoints
    // every iteration and resuming do not change the training.
    let mem = label_efficiency(
        &data,
        &val,
        &base,
        &[1.0],
        &Execution::default(),
        |_| {},
        |_| {},
    )
    .expect("in memory");
    assert!(
        (last(&mem[1]) - last(&all[1])).abs() < 1e-5,
        "{} vs {}",
        last(&mem[1]),
        last(&all[1])
    );

    // A work folder from other settings is refused, naming what differs.
    let longer = TrainConfig {
        iterations: 4,
        ..base.clone()
    };
    let err = label_efficiency(&data, &val, &longer, &[1.0], &all_runs, |_| {}, |_| {})
        .expect_err("other settings")
        .to_string();
    assert!(
        err.contains("labels-100-supervised") && err.contains("iterations 3 (now 4)"),
        "{err}"
    );
    // So is one that would start from other weights (the fine-tuning
    // variant's `--init`), which the checkpoint records.
    let from_other = TrainConfig {
        init: Some(work.join("other.onnx")),
        ..base.clone()
    };
    let err = label_efficiency(&data, &val, &from_other, &[1.0], &all_runs, |_| {}, |_| {})
        .expect_err("other initial weights")
        .to_string();
    assert!(err.contains("init null (now "), "{err}");
    // A job given a run the experiment does not have is refused, not idle.
    let typo = Execution {
        only: Some(vec!["labels-100-semi".into(), "labels-50-sup".into()]),
        ..job.clone()
    };
    let err = label_efficiency(&data, &val, &base, &[1.0, 0.5], &typo, |_| {}, |_| {})
        .expect_err("unknown run")
        .to_string();
    assert!(err.contains("\"labels-50-sup\" is no run"), "{err}");
    std::fs::remove_dir_all(&work).unwrap();
}

//! `hde-train`: datasets, semi-supervised training, evaluation and ONNX
//! export of the heading model. See `hde-train --help`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use hde_train::cli::SyntheticArgs;
use hde_train::data::Dataset;
use hde_train::export::Graph;
use hde_train::train::{TrainConfig, Trainer};
use indicatif::{ProgressBar, ProgressStyle};

mod experiment;
mod label;
mod table2;

use experiment::ExperimentCommand;

/// Train the paper's semi-supervised heading regressor and export it for hde.
#[derive(Parser)]
#[command(name = "hde-train", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render synthetic aerial sequences into a dataset folder
    /// (crops/*.png + index.csv).
    GenSynthetic(GenArgs),
    /// Train (or fine-tune, or resume) a model on a dataset folder.
    Train(TrainArgs),
    /// Evaluate an exported ONNX model through ONNX Runtime.
    Eval(EvalArgs),
    /// Experiments of the paper.
    Experiment {
        #[command(subcommand)]
        which: ExperimentCommand,
    },
    /// Label a recording (`hde run --record-tracks DIR`): from the pose
    /// teacher (--teacher pose), from the tracks' motion (--from-motion:
    /// a walking actor faces where its foot point moves; fixed cameras)
    /// and by hand (DIR/manual.csv or --manual). Per crop a hand label
    /// wins, then the teacher's where it passes its rules and agrees with
    /// the motion, then the motion's (--prefer-motion: the motion's before
    /// the teacher's where they agree). Writes DIR/index.csv's labels
    /// (labels already there that it did not write count as hand labels)
    /// and every candidate with its verdict into DIR/labels.csv. With
    /// --serve, a local web page to check and set the labels by hand.
    Label(label::LabelArgs),
    /// Split a labelled recording by track into a training and a
    /// validation set (index files naming the recording's crops; nothing
    /// is copied), clearing labels listed as wrong.
    Split(SplitArgs),
    /// Copy a trained model into a wider network that computes the same
    /// function (Net2WiderNet), to fine-tune a wider model from it instead
    /// of training one from scratch.
    Widen(WidenArgs),
    /// Export a checkpoint to ONNX.
    Export {
        /// Checkpoint folder (from `train --out`), or an exported .onnx
        /// model to export again (e.g. with or without --mirror-average).
        #[arg(long, required_unless_present = "untrained")]
        checkpoint: Option<PathBuf>,
        /// Export a freshly initialised network of width --alpha instead
        /// (same graph and cost as a trained one: for benchmarks).
        #[arg(long, conflicts_with = "checkpoint")]
        untrained: bool,
        /// Width multiplier of --untrained, or of the network in an .onnx
        /// --checkpoint (a run folder records its own).
        #[arg(long, default_value_t = 0.25)]
        alpha: f64,
        /// Output `.onnx`.
        #[arg(long)]
        out: PathBuf,
        /// Export a graph that runs the network on the crop and on its
        /// mirror image and averages the two (the mirror's vote for π − θ
        /// turned back): exactly mirror-equivariant, about 2.2× the
        /// inference time, same contract and weights. The bundled model is
        /// exported this way (2.5–3.5 points more within 22.5° on a
        /// 1 139-crop validation set); measure yours with `eval`.
        #[arg(long)]
        mirror_average: bool,
    },
}

#[derive(Args)]
struct SplitArgs {
    /// The labelled recording (its index.csv).
    dir: PathBuf,
    /// Validation takes the sequences with `sequence % every == offset`.
    #[arg(long, default_value_t = 4)]
    every: u32,
    /// See --every.
    #[arg(long, default_value_t = 0)]
    offset: u32,
    /// Labels found wrong by eye: cleared on both sides; repeat it for
    /// several lists. By what the crop shows
    /// (seq,box_x0,box_y0,box_x1,box_y1,reason: the video's frame index and
    /// the detector's box; any recording of the same video), or by file
    /// (file,reason: this recording only).
    #[arg(long, value_name = "FILE")]
    reject: Vec<PathBuf>,
    /// Also writes the labels that the --reject lists clear in this
    /// recording as a list by content, which carries over to other
    /// recordings of the same video.
    #[arg(long, value_name = "FILE")]
    save_rejected: Option<PathBuf>,
    /// Holds out the tracks of which at least half the crops are in FILE
    /// (a list by content, as --save-val writes it) instead of --every
    /// and --offset: the same people as an earlier recording of the video.
    #[arg(long, value_name = "FILE")]
    val_list: Option<PathBuf>,
    /// Also writes every crop of the validation side as a list by content
    /// (for --val-list).
    #[arg(long, value_name = "FILE")]
    save_val: Option<PathBuf>,
    /// Output folder of the training side.
    #[arg(long)]
    train: PathBuf,
    /// Output folder of the validation side.
    #[arg(long)]
    val: PathBuf,
}

#[derive(Args)]
struct WidenArgs {
    /// The trained narrow model, an exported .onnx (e.g. the bundled
    /// default, α = 0.25).
    #[arg(long)]
    model: PathBuf,
    /// Width multiplier of the wide network; each of its layers must be a
    /// whole multiple of the narrow one's (0.25 → 0.5 or 1.0, 0.5 → 1.0).
    #[arg(long, default_value_t = 0.5)]
    alpha: f64,
    /// Output `.onnx` (plain graph): give it to `train --init` with the same
    /// --alpha.
    #[arg(long)]
    out: PathBuf,
    /// Zero-sum noise on the copies of each weight, relative to the
    /// tensor's standard deviation: it leaves the output unchanged and lets
    /// the copies part in training.
    #[arg(long, default_value_t = 0.1)]
    noise: f32,
    /// Seeds the noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

#[derive(Args)]
struct GenArgs {
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    synthetic: SyntheticArgs,
}

#[derive(Args)]
struct TrainArgs {
    /// Training dataset folder, or several separated by commas (e.g. your
    /// footage and a synthetic set).
    #[arg(long, value_delimiter = ',', required = true)]
    data: Vec<PathBuf>,
    /// Validation dataset folder (labeled), or several separated by
    /// commas (scored as one set).
    #[arg(long, value_delimiter = ',', required = true)]
    val: Vec<PathBuf>,
    /// Run folder: checkpoints, curve, exported model. An existing checkpoint
    /// there is resumed.
    #[arg(long)]
    out: PathBuf,
    /// Start from these weights (fine-tuning): another run's folder, its
    /// model.bpk, or an exported .onnx model (e.g. the bundled default).
    #[arg(long)]
    init: Option<PathBuf>,
    /// Keep only this fraction of the labels (the rest become unlabeled).
    #[arg(long, default_value_t = 1.0)]
    labeled_fraction: f64,
    /// Width multiplier (0.25, 0.5, 1.0).
    #[arg(long, default_value_t = 0.25)]
    alpha: f64,
    /// Iterations.
    #[arg(long, default_value_t = 1000)]
    iterations: u64,
    /// Labeled batch size.
    #[arg(long, default_value_t = 16)]
    batch: usize,
    /// Unlabeled sequence length per iteration (0: supervised only).
    #[arg(long, default_value_t = 8)]
    sequence: usize,
    /// Weight of the continuity loss.
    #[arg(long, default_value_t = 0.1)]
    lambda: f64,
    /// Continuity loss: triplet (Eq. 6) or similarity (Eq. 2).
    #[arg(long, default_value = "triplet")]
    continuity: String,
    /// Peak learning rate.
    #[arg(long, default_value_t = 2e-3)]
    lr: f64,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Validate every N iterations.
    #[arg(long, default_value_t = 100)]
    validate_every: u64,
    /// Checkpoint every N iterations.
    #[arg(long, default_value_t = 250)]
    checkpoint_every: u64,
    /// Normalise by the batch norms' running statistics in training too, as
    /// in inference (their scale and shift still train): for fine-tuning a
    /// trained model, whose statistics are already right.
    #[arg(long, requires = "init")]
    freeze_batch_norm: bool,
    /// Relative weights of the --data folders, one per folder in the same
    /// order, for the labeled draws and the unlabeled sequences alike
    /// (`1,1` draws half from each however many crops each holds; a 0
    /// leaves a folder out of that). Default: every crop alike.
    #[arg(long, value_delimiter = ',')]
    mix: Vec<f64>,
    /// Augment as real footage needs: besides the mirror, gain and
    /// contrast, a grey crop one time in four (black-and-white film, night
    /// cameras), a 1-2 px blur one time in four and a wider contrast range.
    #[arg(long)]
    augment_real: bool,
    /// Jitter each crop as a detector's box would: a zoom of 0.85-1.15, a
    /// shift of up to 8 % of the crop each way and, one time in three, a
    /// grey patch hiding 20-40 % of the crop on each side (the label stays:
    /// nothing turns). Against learning real crops by heart.
    #[arg(long)]
    augment_box: bool,
    /// Keep the initial weights of the stem and the first K of the 10
    /// depthwise-separable blocks: only the later layers fine-tune (fewer
    /// weights to learn a few hundred real labels by heart). 0: all train.
    #[arg(long, value_name = "K", default_value_t = 0, requires = "init")]
    freeze_blocks: usize,
    /// Also regress the pose teacher's 17 body landmarks (metres) from the
    /// network's pooled features through a training-only layer, weighted
    /// by W: on the labelled crops whose recording's teacher.jsonl has them
    /// (`label --teacher pose` writes them). The exported model is the
    /// heading network alone. 0: off.
    #[arg(long, value_name = "W", default_value_t = 0.0)]
    aux_landmarks: f64,
    /// Draw each labeled crop's class first, uniformly over the classes in
    /// the data, then a crop of that class: cars are seen as often as
    /// persons even when most crops are persons.
    #[arg(long)]
    balance_classes: bool,
}

#[derive(Args)]
struct EvalArgs {
    /// The ONNX model.
    #[arg(long)]
    model: PathBuf,
    /// Dataset folder (labeled crops are scored), or several separated by
    /// commas (scored as one set; --per-sequence keeps them apart).
    #[arg(long, value_delimiter = ',', required = true)]
    data: Vec<PathBuf>,
    /// libonnxruntime.so (default: the daemon's search order).
    #[arg(long)]
    ort_lib: Option<PathBuf>,
    /// Also print each sequence's accuracy, share of front/back flips
    /// (errors > 135°) and median error: where the errors come from.
    #[arg(long)]
    per_sequence: bool,
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template(&format!(
            "{what} {{bar:30}} {{pos}}/{{len}} {{msg}} eta {{eta}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb
}

fn gen(a: GenArgs) -> Result<()> {
    let spec = a.synthetic.spec();
    let pb = bar(spec.sequences as u64, "rendering");
    let data = Dataset::synthetic(&spec, |s| pb.set_position(s as u64))?;
    pb.finish_and_clear();
    data.write(&a.out)
        .with_context(|| format!("writing {}", a.out.display()))?;
    eprintln!(
        "{} crops in {} sequences written to {}",
        data.crops.len(),
        spec.sequences,
        a.out.display()
    );
    Ok(())
}

fn split(a: SplitArgs) -> Result<()> {
    use hde_train::split::{
        content_keys, read_rejected, split, validation_keys, Holdout, Rejections, SplitRule,
    };
    if a.every == 0 || a.offset >= a.every {
        bail!(
            "--offset {} must be below --every {} (which must be ≥ 1)",
            a.offset,
            a.every
        );
    }
    let mut rejected = Rejections::default();
    for p in &a.reject {
        rejected.extend(read_rejected(p)?);
    }
    if let Some(out) = &a.save_rejected {
        save_list(out, &content_keys(&a.dir, &rejected)?, "rejected labels")?;
    }
    let holdout = match &a.val_list {
        None => Holdout::Every(SplitRule {
            every: a.every,
            offset: a.offset,
        }),
        Some(p) => {
            let list = read_rejected(p)?;
            if list.by_content.is_empty() || !list.by_file.is_empty() {
                bail!(
                    "--val-list {}: expected a list by content (seq,box_x0,box_y0,box_x1,box_y1,…), \
                     as --save-val writes it",
                    p.display()
                );
            }
            Holdout::Listed(list.by_content)
        }
    };
    if let Some(out) = &a.save_val {
        save_list(out, &validation_keys(&a.dir, &holdout)?, "validation crops")?;
    }
    let c = split(&a.dir, holdout, &a.train, &a.val, &rejected)?;
    eprintln!(
        "{}: training {} crops ({} labelled) in {}, validation {} crops ({} labelled) in {}; {} labels rejected",
        a.dir.display(),
        c.train.0,
        c.train.1,
        a.train.display(),
        c.val.0,
        c.val.1,
        a.val.display(),
        c.rejected
    );
    if c.unmatched > 0 {
        eprintln!(
            "warning: {} entries of the lists by content match no crop of this recording \
             (its detector found other boxes there): check its labels by eye again",
            c.unmatched
        );
    }
    Ok(())
}

/// Writes a list by content (a CSV with a header) and says how many `what`
/// it holds.
fn save_list(out: &Path, list: &str, what: &str) -> Result<()> {
    std::fs::write(out, list).with_context(|| format!("writing {}", out.display()))?;
    eprintln!(
        "{} {what} written by content to {}",
        list.lines().count().saturating_sub(1),
        out.display()
    );
    Ok(())
}

fn widen(a: WidenArgs) -> Result<()> {
    use rand::SeedableRng;
    if !(a.noise.is_finite() && a.noise >= 0.0) {
        bail!("--noise {} must be a finite number ≥ 0", a.noise);
    }
    let device = burn::tensor::Device::default();
    let wide = hde_train::net::HeadingNet::new(a.alpha, &device);
    let widening = hde_train::import::Widening {
        noise: a.noise,
        rng: rand_chacha::ChaCha8Rng::seed_from_u64(a.seed),
    };
    let model = hde_train::import::load_onnx_weights_widened(wide, &a.model, widening)
        .with_context(|| format!("widening {} to alpha {}", a.model.display(), a.alpha))?;
    hde_train::export::export(&model, Graph::Plain, &a.out)?;
    let (model, out, alpha) = (a.model.display(), a.out.display(), a.alpha);
    eprintln!(
        "widened {model} to alpha {alpha}: {out} (fine-tune it with `train --init {out} --alpha {alpha}`)"
    );
    Ok(())
}

/// The exported graph for `export --mirror-average`.
fn graph(mirror_average: bool) -> Graph {
    if mirror_average {
        Graph::MirrorAveraged
    } else {
        Graph::Plain
    }
}

fn load(dir: &Path) -> Result<Dataset> {
    Dataset::read(dir).with_context(|| format!("reading dataset {}", dir.display()))
}

/// Several dataset folders as one (their sequences kept apart).
fn load_all(dirs: &[PathBuf]) -> Result<Dataset> {
    let mut data = Dataset::default();
    for (k, d) in dirs.iter().enumerate() {
        let mut one = load(d)?;
        one.set_source(u16::try_from(k).context("more than 65 536 --data folders")?);
        data.append(one);
    }
    Ok(data)
}

/// The pose teacher's landmarks on the labelled crops of `data` that have
/// them (`train --aux-landmarks`), counted per `--data` folder.
fn attach_landmarks(data: &mut Dataset, dirs: &[PathBuf]) -> Result<()> {
    let n = hde_train::landmarks::attach(data).context("reading the teacher's landmarks")?;
    for (k, d) in dirs.iter().enumerate() {
        let here = data
            .crops
            .iter()
            .filter(|c| usize::from(c.source) == k && c.landmarks.is_some())
            .count();
        eprintln!(
            "{}: {here} labelled crops with teacher landmarks",
            d.display()
        );
    }
    if n == 0 {
        bail!(
            "--aux-landmarks: no labelled crop of the --data folders has teacher landmarks \
             (run `hde-train label DIR --teacher pose` again on their recordings with the \
             teacher.jsonl moved away: answers written before the teacher wrote \"world\" \
             have none)"
        );
    }
    Ok(())
}

fn train(a: TrainArgs) -> Result<()> {
    let mut data = load_all(&a.data)?;
    if a.labeled_fraction < 1.0 {
        data.keep_labels(a.labeled_fraction, a.seed);
    }
    if a.aux_landmarks > 0.0 {
        attach_landmarks(&mut data, &a.data)?;
    }
    let val = load_all(&a.val)?;
    eprintln!(
        "training on {} crops ({} labeled), validating on {}",
        data.crops.len(),
        data.labeled().len(),
        val.labeled().len()
    );
    let cfg = TrainConfig {
        alpha: a.alpha,
        iterations: a.iterations,
        batch: a.batch,
        sequence: a.sequence,
        lambda: a.lambda,
        continuity: a.continuity,
        lr: a.lr,
        seed: a.seed,
        validate_every: a.validate_every,
        checkpoint_every: a.checkpoint_every,
        freeze_batch_norm: a.freeze_batch_norm,
        balance_classes: a.balance_classes,
        init: a.init,
        mix: a.mix.clone(),
        augment_real: a.augment_real,
        augment_box: a.augment_box,
        freeze_blocks: a.freeze_blocks,
        aux_landmarks: a.aux_landmarks,
        ..TrainConfig::default()
    };
    if !a.mix.is_empty() && a.mix.len() != a.data.len() {
        bail!(
            "--mix has {} weights for {} --data folders: give one per folder",
            a.mix.len(),
            a.data.len()
        );
    }
    if a.mix.iter().any(|w| !(w.is_finite() && *w >= 0.0))
        || (!a.mix.is_empty() && a.mix.iter().all(|w| *w == 0.0))
    {
        bail!(
            "--mix weights must be finite, ≥ 0 and not all 0 (got {:?})",
            a.mix
        );
    }
    let mut t = Trainer::new(cfg, Some(&a.out))?;
    if t.iteration > 0 {
        eprintln!("resuming at iteration {}", t.iteration);
    }
    let pb = bar(t.config.iterations, "training");
    pb.set_position(t.iteration);
    t.run(
        &data,
        &val,
        Some(&a.out),
        |it, mse, cont| {
            pb.set_position(it);
            pb.set_message(format!("mse {mse:.4} cont {cont:.4}"));
        },
        |p| {
            let train = if p.iteration == 0 {
                "start (the --init weights)".to_owned()
            } else if p.train_aux > 0.0 {
                format!(
                    "train |y-f(x)|^2 {:.4}  cont {:.4}  landmarks {:.4} m^2",
                    p.train_mse, p.train_continuity, p.train_aux
                )
            } else {
                format!(
                    "train |y-f(x)|^2 {:.4}  cont {:.4}",
                    p.train_mse, p.train_continuity
                )
            };
            let line = format!(
                "iter {:6}  {train}  val mse {:.4}  AngleDiff {:.1} deg  acc22.5 {:.3}  acc45 {:.3}  ({:.0} s)",
                p.iteration,
                p.val.all.mse,
                p.val.all.angle_diff_deg,
                p.val.all.acc_22_5,
                p.val.all.acc_45,
                pb.elapsed().as_secs_f64()
            );
            if pb.is_hidden() {
                eprintln!("{line}");
            } else {
                pb.println(line);
            }
        },
    )?;
    pb.finish_and_clear();
    let onnx = a.out.join("model.onnx");
    hde_train::export::export(&t.model, Graph::Plain, &onnx)?;
    eprintln!(
        "exported {} after {:.0} s of training",
        onnx.display(),
        t.seconds
    );
    Ok(())
}

fn eval(a: EvalArgs) -> Result<()> {
    let data = load_all(&a.data)?;
    let lib = hde_model::paths::ort_library(a.ort_lib.as_deref(), "")?;
    let preds = hde_train::eval::predict_onnx(&lib, &a.model, &data)?;
    let m = hde_train::eval::metrics(&data, &preds);
    if a.per_sequence {
        for s in hde_train::eval::per_sequence(&data, &preds) {
            eprintln!(
                "sequence {:5} {:6}  n {:3}  acc<22.5 {:.2}  flips {:.2}  median {:5.1} deg",
                s.sequence, s.class, s.n, s.acc_22_5, s.flips, s.median_deg
            );
        }
    }
    for (name, c) in m.rows() {
        eprintln!(
            "{name:6}  n {:5}  MSE {:.4}  AngleDiff {:.4} rad ({:.1} deg)  acc<22.5 {:.3}  acc<45 {:.3}",
            c.n, c.mse, c.angle_diff_rad, c.angle_diff_deg, c.acc_22_5, c.acc_45
        );
    }
    println!("{}", serde_json::to_string(&m)?);
    Ok(())
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Experiment {
            which: ExperimentCommand::LabelEfficiency(a),
        } => experiment::run(a),
        Command::Experiment {
            which: ExperimentCommand::RealTable(a),
        } => table2::run(a),
        Command::GenSynthetic(a) => gen(a),
        Command::Train(a) => train(a),
        Command::Eval(a) => eval(a),
        Command::Widen(a) => widen(a),
        Command::Label(a) => label::run(a),
        Command::Split(a) => split(a),
        Command::Export {
            checkpoint: None,
            alpha,
            out,
            mirror_average,
            ..
        } => {
            let device = burn::tensor::Device::default();
            device.seed(1);
            let model = hde_train::net::HeadingNet::new(alpha, &device);
            hde_train::export::export(&model, graph(mirror_average), &out)?;
            eprintln!(
                "exported an untrained alpha {alpha} network to {}",
                out.display()
            );
            Ok(())
        }
        Command::Export {
            checkpoint: Some(checkpoint),
            alpha,
            out,
            mirror_average,
            ..
        } => {
            let device = burn::tensor::Device::default();
            let model = if checkpoint.extension().is_some_and(|e| e == "onnx") {
                let model = hde_train::net::HeadingNet::new(alpha, &device);
                hde_train::train::load_weights(model, &checkpoint)?
            } else {
                let Some(state) = Trainer::checkpoint_state(&checkpoint)? else {
                    bail!(
                        "{} holds no checkpoint (state.json missing): give a run folder \
                         of `train --out` or an exported .onnx model",
                        checkpoint.display()
                    );
                };
                let model = hde_train::net::HeadingNet::new(state.config.alpha, &device);
                hde_train::train::load_weights(model, &checkpoint)?
            };
            hde_train::export::export(&model, graph(mirror_average), &out)?;
            eprintln!("exported {}", out.display());
            Ok(())
        }
    }
}

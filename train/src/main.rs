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

#[derive(Subcommand)]
enum ExperimentCommand {
    /// Supervised vs semi-supervised with 100 %, 10 % and 1 % of the labels
    /// (same steps and seeds); writes a table and a plot into a report.
    LabelEfficiency(ExperimentArgs),
}

#[derive(Args)]
struct ExperimentArgs {
    /// Training dataset folder.
    #[arg(long, default_value = "runs/data/train2")]
    data: PathBuf,
    /// Validation dataset folder.
    #[arg(long, default_value = "runs/data/val")]
    val: PathBuf,
    /// Report to (re)write; its text outside the results markers is kept.
    #[arg(long, default_value = "train/REPORT.md")]
    report: PathBuf,
    /// Iterations per run.
    #[arg(long, default_value_t = 2000)]
    iterations: u64,
    /// Validate every N iterations.
    #[arg(long, default_value_t = 100)]
    validate_every: u64,
    /// Width multiplier.
    #[arg(long, default_value_t = 0.25)]
    alpha: f64,
    /// Seed (the same for every run).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Label fractions.
    #[arg(long, value_delimiter = ',', default_value = "1.0,0.1,0.01")]
    fractions: Vec<f64>,
    /// Trainings at once, each in its own process on one core (default:
    /// one per core).
    #[arg(long)]
    jobs: Option<usize>,
    /// Train only these runs (`labels-10-semi,…`) and write no report: what
    /// each of the `--jobs` processes is given.
    #[arg(long, value_delimiter = ',', hide = true)]
    only: Option<Vec<String>>,
    /// Start every run from these weights (a run folder or an exported
    /// .onnx), as the paper's drone experiment fine-tunes a pretrained
    /// network; its results go to a section of their own in the report.
    #[arg(long)]
    init: Option<PathBuf>,
    /// Peak learning rate of every run.
    #[arg(long, default_value_t = 2e-3)]
    lr: f64,
    /// Work folder: every run checkpoints into `<work>/labels-<pct>-<method>/`
    /// and a rerun of the same command resumes where it stopped [default:
    /// runs/label-efficiency, or runs/label-efficiency-fine-tuning with
    /// --init].
    #[arg(long)]
    work: Option<PathBuf>,
}

/// What distinguishes the two variants of the experiment.
struct Variant {
    /// Work folder under `runs/`, and the plot's and JSON's file stem.
    name: &'static str,
    /// Report markers `<!-- {marker}:begin … -->` / `<!-- {marker}:end -->`.
    marker: &'static str,
    /// Report section heading.
    heading: &'static str,
}

impl ExperimentArgs {
    fn variant(&self) -> Variant {
        match self.init {
            None => Variant {
                name: "label-efficiency",
                marker: "results",
                heading: "Label efficiency (the paper's Figure 4, on synthetic data)",
            },
            Some(_) => Variant {
                name: "label-efficiency-fine-tuning",
                marker: "results-fine-tuning",
                heading: "Label efficiency when fine-tuning a pretrained network",
            },
        }
    }

    fn work(&self) -> PathBuf {
        self.work
            .clone()
            .unwrap_or_else(|| Path::new("runs").join(self.variant().name))
    }

    /// The flags that define the runs: what each job is given, and the
    /// report's command line.
    fn run_flags(&self) -> Vec<std::ffi::OsString> {
        let fractions: Vec<String> = self.fractions.iter().map(f64::to_string).collect();
        let flags: [(&str, std::ffi::OsString); 8] = [
            ("--data", self.data.clone().into()),
            ("--val", self.val.clone().into()),
            ("--iterations", self.iterations.to_string().into()),
            ("--validate-every", self.validate_every.to_string().into()),
            ("--alpha", self.alpha.to_string().into()),
            ("--seed", self.seed.to_string().into()),
            ("--lr", self.lr.to_string().into()),
            ("--fractions", fractions.join(",").into()),
        ];
        let mut v: Vec<std::ffi::OsString> = flags
            .into_iter()
            .flat_map(|(flag, value)| [flag.into(), value])
            .collect();
        if let Some(init) = &self.init {
            v.extend(["--init".into(), init.clone().into()]);
        }
        v
    }

    /// The command line that reproduces these results.
    fn command(&self) -> String {
        let flags: Vec<String> = self
            .run_flags()
            .iter()
            .map(|f| f.to_string_lossy().into_owned())
            .collect();
        format!("hde-train experiment label-efficiency {}", flags.join(" "))
    }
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
    /// Validation dataset folder (labeled).
    #[arg(long)]
    val: PathBuf,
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
    /// Dataset folder (labeled crops are scored).
    #[arg(long)]
    data: PathBuf,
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
    for d in dirs {
        data.append(load(d)?);
    }
    Ok(data)
}

fn train(a: TrainArgs) -> Result<()> {
    let mut data = load_all(&a.data)?;
    if a.labeled_fraction < 1.0 {
        data.keep_labels(a.labeled_fraction, a.seed);
    }
    let val = load(&a.val)?;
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
        ..TrainConfig::default()
    };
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
    let data = load(&a.data)?;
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

/// `text` with the block between `begin` and `end` replaced by `block`
/// (markers included in `block`), or with `## heading` and `block` appended
/// when it has no such block; the rest of the text is kept.
fn replace_block(text: &str, begin: &str, end: &str, heading: &str, block: &str) -> String {
    match (text.find(begin), text.find(end)) {
        (Some(b), Some(e)) if e > b => {
            format!("{}{block}{}", &text[..b], &text[e + end.len()..])
        }
        _ if text.trim().is_empty() => format!("# hde-train report\n\n## {heading}\n\n{block}\n"),
        _ => format!("{}\n\n## {heading}\n\n{block}\n", text.trim_end()),
    }
}

fn experiment(a: ExperimentArgs) -> Result<()> {
    let base = TrainConfig {
        alpha: a.alpha,
        iterations: a.iterations,
        validate_every: a.validate_every,
        seed: a.seed,
        lr: a.lr,
        init: a.init.clone(),
        ..TrainConfig::default()
    };
    let work = a.work();
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let jobs = a.jobs.unwrap_or(cores).max(1);
    if a.only.is_none() && jobs > 1 {
        // The jobs train; this process then reads every run back.
        run_jobs(&a, &work, jobs)?;
    } else if a.only.is_none() {
        eprintln!(
            "{} runs; checkpoints in {} (rerun the command to resume)",
            a.fractions.len() * 2,
            work.display()
        );
    }
    let data = load(&a.data)?;
    let val = load(&a.val)?;
    let exec = hde_train::experiment::Execution {
        work: Some(work.clone()),
        only: a.only.clone(),
        ..Default::default()
    };
    let total = a.fractions.len() as u64 * 2 * a.iterations;
    let pb = bar(total, "experiment");
    if a.only.is_some() {
        // A job of a parallel experiment: its parent draws the bar.
        pb.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let runs = hde_train::experiment::label_efficiency(
        &data,
        &val,
        &base,
        &a.fractions,
        &exec,
        |r| {
            let v = r
                .curve
                .last()
                .map(|p| p.val.all.clone())
                .unwrap_or_default();
            let line = format!(
                "{}: val MSE {:.4}, acc22.5 {:.3} ({:.0} s)",
                r.name(),
                v.mse,
                v.acc_22_5,
                r.seconds
            );
            if pb.is_hidden() {
                eprintln!("{line}");
            } else {
                pb.println(line);
            }
        },
        |n| pb.inc(n),
    )?;
    if a.only.is_some() {
        // One job of a parallel experiment: the parent writes the report.
        return Ok(());
    }
    pb.finish_and_clear();
    let dir = a.report.parent().unwrap_or(Path::new("."));
    let variant = a.variant();
    let name = variant.name;
    let png = dir.join(format!("{name}.png"));
    hde_train::experiment::plot(&runs, &png)?;
    std::fs::write(
        dir.join(format!("{name}.json")),
        serde_json::to_string_pretty(&runs)?,
    )?;
    let marker = variant.marker;
    let start = match &a.init {
        None => "random initialisation".to_owned(),
        Some(init) => format!("every run starts from {}", init.display()),
    };
    let begin =
        format!("<!-- {marker}:begin (written by `hde-train experiment label-efficiency`) -->");
    let end = format!("<!-- {marker}:end -->");
    let results = format!(
        "{begin}\n\nCommand: `{}`\n\
         ({} training crops, {} validation crops; {start}, peak learning rate {}; {} CPU cores, {} trainings at a time; batch 16 labeled + one 8-frame unlabeled sequence per \
         iteration for the semi-supervised runs, λ = {}, triplet continuity loss (Eq. 6)).\n\n{}\n![validation loss curves]({name}.png)\n\n{end}",
        a.command(),
        data.crops.len(),
        val.labeled().len(),
        a.lr,
        cores,
        jobs,
        base.lambda,
        hde_train::experiment::table(&runs),
    );
    let old = std::fs::read_to_string(&a.report).unwrap_or_default();
    std::fs::write(
        &a.report,
        replace_block(&old, &begin, &end, variant.heading, &results),
    )?;
    eprintln!("wrote {} and {}", a.report.display(), png.display());
    Ok(())
}

/// Splits the experiment's runs among `jobs` child processes of this
/// command (`--only`), all checkpointing into the work folder, and shows
/// their progress from the checkpoints until every one has finished.
fn run_jobs(a: &ExperimentArgs, work: &Path, jobs: usize) -> Result<()> {
    use hde_train::experiment::{plan, run_id};
    let mut runs = plan(&a.fractions);
    // The longer semi-supervised runs first, dealt round-robin: the jobs
    // finish closer together.
    runs.sort_by_key(|r| !r.1);
    let ids: Vec<String> = runs.iter().map(|&(f, s)| run_id(f, s)).collect();
    let exe = std::env::current_exe().context("cannot find the hde-train executable")?;
    let mut children = Vec::new();
    for j in 0..jobs.min(ids.len()) {
        let mine: Vec<&str> = ids
            .iter()
            .skip(j)
            .step_by(jobs)
            .map(String::as_str)
            .collect();
        let child = std::process::Command::new(&exe)
            .args(["experiment", "label-efficiency"])
            .args(a.run_flags())
            .arg("--work")
            .arg(work)
            .args(["--jobs", "1", "--only", &mine.join(",")])
            .spawn()
            .with_context(|| format!("cannot start job {j} ({})", mine.join(", ")))?;
        children.push((mine.join(", "), child));
    }
    eprintln!(
        "{} runs in {} processes; checkpoints in {} (rerun the command to resume)",
        ids.len(),
        children.len(),
        work.display()
    );
    let pb = bar(ids.len() as u64 * a.iterations, "experiment");
    let mut failed = Vec::new();
    while !children.is_empty() {
        std::thread::sleep(std::time::Duration::from_secs(1));
        let done: u64 = ids
            .iter()
            .filter_map(|id| Trainer::checkpoint_state(&work.join(id)).ok().flatten())
            .map(|s| s.iteration)
            .sum();
        pb.set_position(done);
        let mut still = Vec::new();
        for (what, mut child) in children {
            match child.try_wait() {
                Ok(None) => still.push((what, child)),
                Ok(Some(status)) if status.success() => {}
                Ok(Some(status)) => failed.push(format!("{what}: {status}")),
                Err(e) => failed.push(format!("{what}: {e}")),
            }
        }
        children = still;
    }
    pb.finish_and_clear();
    if !failed.is_empty() {
        bail!(
            "experiment jobs failed ({}); their errors are above, and a rerun resumes the rest",
            failed.join("; ")
        );
    }
    Ok(())
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Experiment {
            which: ExperimentCommand::LabelEfficiency(a),
        } => experiment(a),
        Command::GenSynthetic(a) => gen(a),
        Command::Train(a) => train(a),
        Command::Eval(a) => eval(a),
        Command::Widen(a) => widen(a),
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

#[cfg(test)]
mod tests {
    use super::*;

    fn experiment_args(argv: &[&str]) -> ExperimentArgs {
        let argv = ["hde-train", "experiment", "label-efficiency"]
            .iter()
            .chain(argv);
        match Cli::try_parse_from(argv).expect("valid flags").command {
            Command::Experiment {
                which: ExperimentCommand::LabelEfficiency(a),
            } => a,
            _ => unreachable!("parsed as an experiment"),
        }
    }

    #[test]
    fn the_reported_command_line_defines_the_same_runs() {
        for argv in [
            &[][..],
            &[
                "--init",
                "runs/p.onnx",
                "--lr",
                "1e-3",
                "--fractions",
                "1,0.1",
            ][..],
        ] {
            let a = experiment_args(argv);
            let command = a.command();
            let words: Vec<&str> = command.split(' ').collect();
            assert_eq!(words[..3], ["hde-train", "experiment", "label-efficiency"]);
            let again = experiment_args(&words[3..]);
            assert_eq!(again.run_flags(), a.run_flags(), "{command}");
            assert_eq!(again.work(), a.work());
        }
        let fine = experiment_args(&["--init", "m.onnx"]);
        assert_eq!(fine.work(), Path::new("runs/label-efficiency-fine-tuning"));
        assert!(fine.command().ends_with("--init m.onnx"));
    }

    #[test]
    fn a_results_block_is_replaced_in_place_or_appended_and_the_text_around_is_kept() {
        let (b, e) = ("<!-- r:begin -->", "<!-- r:end -->");
        let report = "# R\n\nintro\n\n<!-- r:begin -->\nold\n<!-- r:end -->\n\noutro\n";
        let new = replace_block(report, b, e, "H", "<!-- r:begin -->\nnew\n<!-- r:end -->");
        assert_eq!(
            new,
            "# R\n\nintro\n\n<!-- r:begin -->\nnew\n<!-- r:end -->\n\noutro\n"
        );

        // Another experiment's block goes after the text, under its heading.
        let (b2, e2) = ("<!-- f:begin -->", "<!-- f:end -->");
        let both = replace_block(&new, b2, e2, "Fine", "<!-- f:begin -->\nft\n<!-- f:end -->");
        assert!(both.starts_with(new.trim_end()), "{both}");
        assert!(both.ends_with("outro\n\n## Fine\n\n<!-- f:begin -->\nft\n<!-- f:end -->\n"));
        // Rewriting it again leaves the first block alone.
        let again = replace_block(
            &both,
            b2,
            e2,
            "Fine",
            "<!-- f:begin -->\nft2\n<!-- f:end -->",
        );
        assert_eq!(again, both.replace("\nft\n", "\nft2\n"));

        // No report yet: a new one.
        assert_eq!(
            replace_block("", b, e, "H", "X"),
            "# hde-train report\n\n## H\n\nX\n"
        );
    }
}

//! `hde-train experiment`: the paper's experiments, each a set of training
//! runs (one process per core, each resumable) and a report section.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use hde_train::train::{TrainConfig, Trainer};

use crate::{bar, load};

#[derive(Subcommand)]
pub(crate) enum ExperimentCommand {
    /// Supervised vs semi-supervised with 100 %, 10 % and 1 % of the labels
    /// (same steps and seeds); writes a table and a plot into a report.
    LabelEfficiency(ExperimentArgs),
    /// The paper's Table II on real video: the synthetic-only model, then
    /// fine-tuned on the real recordings with labels only (SL) and with
    /// labels + the continuity loss (SSL), with every label and with a few
    /// per video; scored on held-out real tracks, into the report.
    RealTable(crate::table2::RealTableArgs),
}

#[derive(Args)]
pub(crate) struct ExperimentArgs {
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

/// `text` with the block between `begin` and `end` replaced by `block`
/// (markers included in `block`), or with `## heading` and `block` appended
/// when it has no such block; the rest of the text is kept.
pub(crate) fn replace_block(
    text: &str,
    begin: &str,
    end: &str,
    heading: &str,
    block: &str,
) -> String {
    match (text.find(begin), text.find(end)) {
        (Some(b), Some(e)) if e > b => {
            format!("{}{block}{}", &text[..b], &text[e + end.len()..])
        }
        _ if text.trim().is_empty() => format!("# hde-train report\n\n## {heading}\n\n{block}\n"),
        _ => format!("{}\n\n## {heading}\n\n{block}\n", text.trim_end()),
    }
}

/// Runs an experiment (resuming what a previous call left) and writes its
/// report section.
pub(crate) fn run(a: ExperimentArgs) -> Result<()> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Cli, Command};
    use clap::Parser;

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

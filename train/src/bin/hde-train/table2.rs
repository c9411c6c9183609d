//! `hde-train experiment real-table`: the paper's Table II on real video,
//! into a section of the report.

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use clap::Args;
use hde_train::table2::{real_table, Folders};
use hde_train::train::TrainConfig;

use crate::experiment::replace_block;
use crate::load;

#[derive(Args)]
pub(crate) struct RealTableArgs {
    /// Synthetic training folders (their labels are kept in every run).
    #[arg(long, value_delimiter = ',', default_value = "runs/data/train2")]
    synthetic: Vec<PathBuf>,
    /// Real training folders (recorded, labelled, split by track): their
    /// labels follow each run's budget, their sequences feed the
    /// continuity loss.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "runs/real/ms-train-checked,runs/real/s2d-train"
    )]
    real: Vec<PathBuf>,
    /// Weights of the synthetic then the real folders (as `train --mix`).
    #[arg(long, value_delimiter = ',', default_value = "1,1,0.3")]
    mix: Vec<f64>,
    /// The real validation folders (held-out tracks, checked by eye).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "runs/real/ms-val,runs/real/s2d-val"
    )]
    val: Vec<PathBuf>,
    /// The model trained on synthetic scenes that every run starts from
    /// (the paper's "synthetic only" row; the bundled default has seen real
    /// footage).
    #[arg(long, default_value = "models/heading-mobilenet-a025-synthetic.onnx")]
    init: PathBuf,
    /// Iterations per fine-tune.
    #[arg(long, default_value_t = 600)]
    iterations: u64,
    /// Labels per real video in the few-label rows (the paper's 6).
    #[arg(long, default_value_t = 6)]
    few: usize,
    /// Peak learning rate.
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    /// Seed (the same for every run).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Keep the --init weights of the stem and the first K blocks in every
    /// fine-tune (as `train --freeze-blocks`).
    #[arg(long, value_name = "K", default_value_t = 0)]
    freeze_blocks: usize,
    /// Report to (re)write; its text outside the results markers is kept.
    #[arg(long, default_value = "train/REPORT.md")]
    report: PathBuf,
    /// Work folder: one checkpointed folder per run; rerun to resume.
    #[arg(long, default_value = "runs/table2")]
    work: PathBuf,
}

impl RealTableArgs {
    fn command(&self) -> String {
        let list = |v: &[PathBuf]| {
            v.iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(",")
        };
        let mix: Vec<String> = self.mix.iter().map(f64::to_string).collect();
        let freeze = match self.freeze_blocks {
            0 => String::new(),
            k => format!(" --freeze-blocks {k}"),
        };
        format!(
            "hde-train experiment real-table --synthetic {} --real {} --mix {} --val {} --init {} \
             --iterations {} --few {} --lr {} --seed {}{freeze}",
            list(&self.synthetic),
            list(&self.real),
            mix.join(","),
            list(&self.val),
            self.init.display(),
            self.iterations,
            self.few,
            self.lr,
            self.seed
        )
    }
}

/// Runs the table (resuming what a previous call left) and writes its
/// report section.
pub(crate) fn run(a: RealTableArgs) -> Result<()> {
    if a.mix.len() != a.synthetic.len() + a.real.len() {
        bail!(
            "--mix has {} weights for {} folders (--synthetic then --real): one per folder",
            a.mix.len(),
            a.synthetic.len() + a.real.len()
        );
    }
    let mut folders = Vec::new();
    for d in &a.synthetic {
        folders.push((load(d)?, false));
    }
    for d in &a.real {
        folders.push((load(d)?, true));
    }
    let mut val = hde_train::data::Dataset::default();
    for d in &a.val {
        val.append(load(d)?);
    }
    let base = TrainConfig {
        iterations: a.iterations,
        lr: a.lr,
        seed: a.seed,
        init: Some(a.init.clone()),
        freeze_batch_norm: true,
        balance_classes: true,
        augment_real: true,
        mix: a.mix.clone(),
        checkpoint_every: 100,
        freeze_blocks: a.freeze_blocks,
        ..TrainConfig::default()
    };
    eprintln!(
        "{} fine-tunes of {} iterations, one after another; checkpoints in {} (rerun the command to resume)",
        hde_train::table2::plan(a.few).len(),
        a.iterations,
        a.work.display()
    );
    let rows = real_table(&Folders { folders }, &val, &base, a.few, &a.work, |r| {
        eprintln!(
            "{} ({} real labels): acc22.5 {:.3}, acc45 {:.3}, AngleDiff {:.1} deg ({:.0} s)",
            r.method,
            r.real_labels,
            r.val.all.acc_22_5,
            r.val.all.acc_45,
            r.val.all.angle_diff_deg,
            r.seconds
        )
    })?;
    let dir = a.report.parent().unwrap_or(Path::new("."));
    std::fs::write(
        dir.join("table2-real.json"),
        serde_json::to_string_pretty(&rows)?,
    )?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let begin = "<!-- table2-real:begin (written by `hde-train experiment real-table`) -->";
    let end = "<!-- table2-real:end -->";
    let block = format!(
        "{begin}\n\nCommand: `{}`\n({} validation labels on held-out real tracks; every \
         fine-tune starts from the synthetic-only model, batch 16 labeled crops drawn by folder \
         weight + one 8-frame sequence for the SSL rows, λ = {}, frozen batch norms, balanced \
         classes, real-footage augmentation; scored by the plain network; {cores} CPU cores).\n\n{}\n{end}",
        a.command(),
        val.labeled().len(),
        base.lambda,
        hde_train::table2::table(&rows),
    );
    let old = std::fs::read_to_string(&a.report).unwrap_or_default();
    std::fs::write(
        &a.report,
        replace_block(&old, begin, end, "Table II on real video", &block),
    )?;
    eprintln!("wrote {}", a.report.display());
    Ok(())
}

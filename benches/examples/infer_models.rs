//! Batch-1 heading inference of several models, timed as the infer stage
//! runs them (the inference table of `make bench`, without the 13-minute
//! rest), each against the first model measured in the same run.
//!
//! ```sh
//! cargo run --release -p hde-benches --example infer_models -- \
//!     models/heading-mobilenet-a025.onnx m-mirror-averaged.onnx
//! ```
//!
//! Models are measured in turn, `--rounds` times over, so a change in the
//! machine's load reaches every model alike; each figure is the median of
//! the rounds' medians.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use hde_benches::measure::Distribution;

/// Times heading models through ONNX Runtime, against the first one.
#[derive(Parser)]
struct Cli {
    /// ONNX models; the first is the baseline of the ratios.
    #[arg(required = true)]
    models: Vec<PathBuf>,
    /// ONNX Runtime intra-op threads.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Timed runs per model and round.
    #[arg(long, default_value_t = 200)]
    runs: usize,
    /// Rounds over all models.
    #[arg(long, default_value_t = 5)]
    rounds: usize,
    /// libonnxruntime.so (default: the daemon's search order).
    #[arg(long)]
    ort_lib: Option<PathBuf>,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let ort = hde_model::paths::ort_library(cli.ort_lib.as_deref(), "")
        .context("ONNX Runtime library (run `make setup`)")?;
    let machine = hde_benches::measure::machine();
    let mut p50 = vec![Vec::new(); cli.models.len()];
    let mut cpu = vec![Vec::new(); cli.models.len()];
    for _ in 0..cli.rounds.max(1) {
        for (k, m) in cli.models.iter().enumerate() {
            let r = hde_benches::inference::measure(&ort, m, cli.threads, cli.runs, 20)
                .with_context(|| format!("inference {}", m.display()))?;
            p50[k].push(r.latency_us.p50);
            cpu[k].push(r.cpu_us_per_run);
        }
    }
    println!(
        "{} × {}, load {:.2}; {} thread(s), {} rounds of {} runs",
        machine.cores, machine.cpu, machine.load_1m, cli.threads, cli.rounds, cli.runs
    );
    println!("| model | median µs | CPU µs/run | × first |");
    println!("|---|---|---|---|");
    let median = |v: &[f64]| Distribution::of(v).p50;
    let base = median(&p50[0]);
    for (k, m) in cli.models.iter().enumerate() {
        let t = median(&p50[k]);
        println!(
            "| {} | {t:.0} | {:.0} | {:.2} |",
            m.display(),
            median(&cpu[k]),
            t / base
        );
    }
    Ok(())
}

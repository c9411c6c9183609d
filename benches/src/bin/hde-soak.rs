//! `hde-soak`: runs the pipeline for a long time and reports the growth of
//! memory, file descriptors and shared memory per hour (`make soak`).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Parser;
use hde_benches::measure;
use hde_benches::soak::{self, SoakOptions};

/// Soak test of hde: resident memory, open file descriptors and shared
/// memory sampled at an interval while the pipeline runs.
#[derive(Parser)]
#[command(name = "hde-soak", version, about)]
struct Cli {
    /// Minutes to run.
    #[arg(long, default_value_t = 60.0)]
    minutes: f64,
    /// Sampling interval, seconds.
    #[arg(long, default_value_t = 60.0)]
    interval_s: f64,
    /// Frame rate.
    #[arg(long, default_value_t = 60.0)]
    fps: f64,
    /// Render live (0) or replay this many pre-rendered frames.
    #[arg(long, default_value_t = 60)]
    prerender: u32,
    /// Where SOAK.md and results/soak.json go.
    #[arg(long, default_value = "benches")]
    out: PathBuf,
    /// The `hde` binary (default: beside this one).
    #[arg(long)]
    hde: Option<PathBuf>,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let hde = measure::hde_binary(cli.hde.as_deref()).map_err(anyhow::Error::msg)?;
    if !(cli.minutes > 0.0 && cli.interval_s > 0.0) {
        bail!("--minutes and --interval-s must be positive");
    }
    let machine = measure::machine();
    let o = SoakOptions {
        hde,
        fps: cli.fps,
        duration: Duration::from_secs_f64(cli.minutes * 60.0),
        interval: Duration::from_secs_f64(cli.interval_s),
        prefix: format!("hdesoak{}", std::process::id()),
        prerender: cli.prerender,
    };
    let r = soak::run(&o, |s| {
        eprintln!(
            "{:7.1} min  rss {:7.2} MB  anon {:6.2} MB  fds {:4}  shm {:6.2} MB  poses {}",
            s.t_s / 60.0,
            s.rss_bytes as f64 / 1048576.0,
            s.anon_bytes as f64 / 1048576.0,
            s.fds,
            s.shm_allocated_bytes as f64 / 1048576.0,
            s.poses
        )
    })
    .context("soak run")?;
    let date = measure::utc_date();
    let res = cli.out.join("results");
    std::fs::create_dir_all(&res).context("results folder")?;
    std::fs::write(res.join("soak.json"), serde_json::to_string_pretty(&r)?)
        .context("writing soak.json")?;
    std::fs::write(cli.out.join("SOAK.md"), soak::markdown(&r, &machine, &date))
        .context("writing SOAK.md")?;
    println!(
        "growth per hour: rss {:+.2} MB, anon {:+.2} MB, fds {:+.2}, shm {:+.2} MB",
        r.rss_per_hour / 1048576.0,
        r.anon_per_hour / 1048576.0,
        r.fds_per_hour,
        r.shm_per_hour / 1048576.0
    );
    Ok(())
}

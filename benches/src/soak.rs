//! Soak: the pipeline at a fixed rate for a long time, sampling every
//! process's resident memory and open file descriptors and the instance's
//! shared memory at a fixed interval; growth per hour is the slope of a
//! least-squares line through the samples after the first one.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::measure;
use crate::pipeline::{self, Pipeline, PipelineError};

/// What to run.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    /// The `hde` binary.
    pub hde: PathBuf,
    /// Frame rate.
    pub fps: f64,
    /// Run length.
    pub duration: Duration,
    /// Sampling interval.
    pub interval: Duration,
    /// Unique instance prefix.
    pub prefix: String,
    /// Replay-set size of the synthetic source (0: render live).
    pub prerender: u32,
}

/// One sample.
#[derive(Debug, Clone, Serialize)]
pub struct SoakSample {
    /// Seconds since the start.
    pub t_s: f64,
    /// Resident memory of the supervisor and all stages, bytes.
    pub rss_bytes: u64,
    /// Of which anonymous (heap, stacks), bytes.
    pub anon_bytes: u64,
    /// Open file descriptors of the supervisor and all stages.
    pub fds: u64,
    /// Shared-memory segments of the instance, apparent bytes.
    pub shm_bytes: u64,
    /// Shared memory allocated, bytes.
    pub shm_allocated_bytes: u64,
    /// Poses the soak's own subscriber received so far.
    pub poses: u64,
}

/// A soak run.
#[derive(Debug, Clone, Serialize)]
pub struct SoakResult {
    /// Frame rate.
    pub fps: f64,
    /// Seconds run.
    pub seconds: f64,
    /// Samples.
    pub samples: Vec<SoakSample>,
    /// Growth per hour of RSS, anonymous memory, fds, shared memory.
    pub rss_per_hour: f64,
    /// Anonymous memory growth per hour, bytes.
    pub anon_per_hour: f64,
    /// File descriptors per hour.
    pub fds_per_hour: f64,
    /// Shared memory (allocated) per hour, bytes.
    pub shm_per_hour: f64,
    /// The summary `hde run` printed at the end.
    pub summary: serde_json::Value,
}

/// Least-squares slope of `y` over `x` (0 with fewer than two points).
pub fn slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    if points.len() < 2 {
        return 0.0;
    }
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}

/// Runs the soak.
pub fn run(
    o: &SoakOptions,
    mut progress: impl FnMut(&SoakSample),
) -> Result<SoakResult, PipelineError> {
    let cfg = pipeline::instance_config(&o.prefix, o.fps, o.prerender);
    let mut run = Pipeline::start::<&str>(&o.hde, cfg, &[], "warn")?;
    let t0 = Instant::now();
    let mut next = t0;
    let mut received = 0u64;
    let mut samples = Vec::new();
    while t0.elapsed() < o.duration + Duration::from_millis(10) {
        if let Some(st) = run.exited()? {
            return Err(PipelineError::Run(format!("exited early with {st}")));
        }
        let poses = &run.ports().poses;
        let _ = poses
            .listener
            .timed_wait(|_| {}, Duration::from_millis(100));
        while let Ok(Some(_)) = poses.sub.receive() {
            received += 1;
        }
        if Instant::now() >= next {
            next += o.interval;
            let (mut rss, mut anon, mut fds) = (0, 0, 0);
            for (_, pid) in run.processes() {
                if let Some(r) = measure::resident(pid) {
                    rss += r.total;
                    anon += r.anon;
                }
                fds += measure::fd_count(pid).unwrap_or(0);
            }
            let (shm, shm_alloc) = measure::shm_usage(&run.cfg.instance.iceoryx2_prefix);
            let s = SoakSample {
                t_s: t0.elapsed().as_secs_f64(),
                rss_bytes: rss,
                anon_bytes: anon,
                fds,
                shm_bytes: shm,
                shm_allocated_bytes: shm_alloc,
                poses: received,
            };
            progress(&s);
            samples.push(s);
        }
    }
    run.terminate()?;
    let summary = run.finish()?;
    // Start-up and the first cycles through the shared-memory pools fill
    // pages once; growth is judged after a warm-up of a quarter of the run
    // (at most 5 minutes).
    let warmup_s = (o.duration.as_secs_f64() / 4.0).min(300.0);
    let per_hour = |f: &dyn Fn(&SoakSample) -> u64| {
        let pts: Vec<(f64, f64)> = samples
            .iter()
            .filter(|s| s.t_s >= warmup_s)
            .map(|s| (s.t_s / 3600.0, f(s) as f64))
            .collect();
        slope(&pts)
    };
    Ok(SoakResult {
        fps: o.fps,
        seconds: t0.elapsed().as_secs_f64(),
        rss_per_hour: per_hour(&|s| s.rss_bytes),
        anon_per_hour: per_hour(&|s| s.anon_bytes),
        fds_per_hour: per_hour(&|s| s.fds),
        shm_per_hour: per_hour(&|s| s.shm_allocated_bytes),
        samples,
        summary,
    })
}

/// The soak report in Markdown.
pub fn markdown(r: &SoakResult, machine: &measure::Machine, date: &str) -> String {
    let mb = |b: f64| b / 1048576.0;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# hde soak report\n\n`make soak` on {date} — {} × {}, Linux {}: the pipeline at {} fps \
         for {:.0} minutes, sampled every minute (supervisor + all stages). Growth per hour is \
         the least-squares slope after a warm-up of a quarter of the run (at most 5 minutes).\n",
        machine.cores,
        machine.cpu,
        machine.kernel,
        r.fps,
        r.seconds / 60.0
    );
    let _ = writeln!(
        s,
        "| growth per hour | |\n|---|---|\n| resident memory | {:+.2} MB/h |\n| of which anonymous | {:+.2} MB/h |\n| open file descriptors | {:+.2} /h |\n| shared memory allocated | {:+.2} MB/h |\n",
        mb(r.rss_per_hour),
        mb(r.anon_per_hour),
        r.fds_per_hour,
        mb(r.shm_per_hour)
    );
    let _ = writeln!(s, "Summary of the run: `{}`\n", r.summary);
    let _ = writeln!(
        s,
        "| minute | RSS MB | anon MB | fds | shm MB (allocated) | poses |\n|---|---|---|---|---|---|"
    );
    for x in &r.samples {
        let _ = writeln!(
            s,
            "| {:.1} | {:.2} | {:.2} | {} | {:.2} | {} |",
            x.t_s / 60.0,
            mb(x.rss_bytes as f64),
            mb(x.anon_bytes as f64),
            x.fds,
            mb(x.shm_allocated_bytes as f64),
            x.poses
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slope_is_least_squares() {
        assert_eq!(slope(&[(0.0, 1.0), (1.0, 3.0), (2.0, 5.0)]), 2.0);
        assert_eq!(slope(&[(0.0, 1.0)]), 0.0);
        let noisy = [(0.0, 10.0), (1.0, 10.0), (2.0, 11.0), (3.0, 10.0)];
        assert!((slope(&noisy) - 0.1).abs() < 1e-12);
    }
}

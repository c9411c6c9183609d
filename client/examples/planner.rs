//! A minimal planner: prints every actor pose as one line and reports the
//! stream's health when it goes stale.
//!
//! ```text
//! cargo run --release -p hde-client --example planner -- [--prefix hde] [--iceoryx2-prefix P] [--count N] [--timeout-s S]
//! ```
//!
//! Exits 0 after `--count` poses (default: run forever), 2 if no pose came
//! for `--timeout-s` seconds (default 10).

use std::process::ExitCode;
use std::time::{Duration, Instant};

use hde_client::{Health, PoseSubscriber};

fn main() -> ExitCode {
    let mut prefix = "hde".to_owned();
    let mut iox = String::new();
    let mut count: Option<u64> = None;
    let mut timeout = Duration::from_secs(10);
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().unwrap_or_default();
        match a.as_str() {
            "--prefix" => prefix = value(),
            "--iceoryx2-prefix" => iox = value(),
            "--count" => count = value().parse().ok(),
            "--timeout-s" => timeout = Duration::from_secs_f64(value().parse().unwrap_or(10.0)),
            _ => {
                eprintln!(
                    "usage: planner [--prefix P] [--iceoryx2-prefix P] [--count N] [--timeout-s S]"
                );
                return ExitCode::from(64);
            }
        }
    }
    let mut poses = match PoseSubscriber::builder()
        .prefix(&prefix)
        .iceoryx2_prefix(&iox)
        .create()
    {
        Ok(p) => p,
        Err(e) => {
            eprintln!("planner: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut seen = 0u64;
    let mut last = Instant::now();
    let mut was_stale = false;
    loop {
        match poses.wait_each(Duration::from_millis(100)) {
            Ok(Some(p)) => {
                last = Instant::now();
                seen += 1;
                let age_ms = poses.age().map_or(f64::NAN, |a| a.as_secs_f64() * 1e3);
                println!(
                    "seq={} valid={} x={:.3} y={:.3} theta={:.3} age_ms={:.2} status={:#x}",
                    p.meta.seq,
                    p.is_valid(),
                    p.x,
                    p.y,
                    p.theta_world,
                    age_ms,
                    p.status
                );
                was_stale = false;
                if count.is_some_and(|c| seen >= c) {
                    return ExitCode::SUCCESS;
                }
            }
            Ok(None) => {
                let h = poses.health();
                if matches!(h, Health::Stale { .. } | Health::PipelineDown { .. }) && !was_stale {
                    println!("health={h:?}");
                    was_stale = true;
                }
                if last.elapsed() > timeout {
                    eprintln!("planner: no pose for {timeout:?} ({h:?})");
                    return ExitCode::from(2);
                }
            }
            Err(e) => {
                eprintln!("planner: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
}

//! The fp32 multiply-add ceiling of one core, and what a network of a given
//! size would need of it to run within a time: the bound behind decision
//! 0011's "the detector ≤ 8 ms is not reachable on this CPU".
//!
//! ```sh
//! cargo run --release -p hde-benches --example fma_peak -- --gmac 0.673 --within-ms 8
//! ```
//!
//! The loop keeps twelve independent AVX2 FMA chains busy (enough to cover
//! the FMA latency on both FMA pipes of current x86-64 cores), eight fp32
//! lanes each, so it measures the issue rate, not a dependency chain; the
//! figure is the best of `--rounds` rounds (the ceiling, not a typical run).
//! A convolution engine reaches a fraction of it (ONNX Runtime's and
//! XNNPACK's fp32 kernels ran the detector at 50–58 % of it here). Needs
//! x86-64 with AVX2 and FMA; elsewhere it says so and exits.

use anyhow::{bail, Result};
use clap::Parser;

/// Measures one core's fp32 FMA throughput (GMAC/s) and compares a model's
/// multiply-accumulates with it.
#[derive(Parser)]
struct Cli {
    /// The model's multiply-accumulates per run, in billions (the detector,
    /// SSD-MobileNetV2 at 300×300: 0.673, its convolutions' sum).
    #[arg(long, default_value_t = 0.673)]
    gmac: f64,
    /// The time the model should run within, ms.
    #[arg(long, default_value_t = 8.0)]
    within_ms: f64,
    /// Rounds; the best one is reported.
    #[arg(long, default_value_t = 7)]
    rounds: usize,
}

/// The measurement itself: x86-64 only.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use anyhow::{bail, Result};
    use std::arch::x86_64::*;

    /// Chains in flight and iterations per round.
    const CHAINS: usize = 12;
    const ITERATIONS: usize = 20_000_000;

    #[target_feature(enable = "avx2,fma")]
    unsafe fn fma_round(iterations: usize, seed: f32) -> f32 {
        // c ← 0.999999 c + 1e-7 stays near 0.1: no overflow, no denormals.
        let a = _mm256_set1_ps(0.999_999);
        let b = _mm256_set1_ps(1e-7);
        let mut acc = [_mm256_set1_ps(seed); CHAINS];
        for _ in 0..iterations {
            for c in acc.iter_mut() {
                *c = _mm256_fmadd_ps(*c, a, b);
            }
        }
        let mut sum = _mm256_setzero_ps();
        for c in acc {
            sum = _mm256_add_ps(sum, c);
        }
        let mut lanes = [0f32; 8];
        _mm256_storeu_ps(lanes.as_mut_ptr(), sum);
        lanes.iter().sum()
    }

    /// The best round's multiply-accumulates per second, in billions.
    pub fn peak_gmac_per_s(rounds: usize) -> Result<f64> {
        if !(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")) {
            bail!("this CPU has no AVX2 + FMA: the ceiling this example measures does not apply");
        }
        let mut best = 0f64;
        for r in 0..rounds.max(1) {
            let start = std::time::Instant::now();
            // SAFETY: AVX2 and FMA were detected above.
            let out = unsafe { fma_round(ITERATIONS, 1.0 + r as f32) };
            let secs = start.elapsed().as_secs_f64();
            std::hint::black_box(out);
            best = best.max((ITERATIONS * CHAINS * 8) as f64 / secs / 1e9);
        }
        Ok(best)
    }
}

#[cfg(target_arch = "x86_64")]
use x86::peak_gmac_per_s;

#[cfg(not(target_arch = "x86_64"))]
fn peak_gmac_per_s(_rounds: usize) -> Result<f64> {
    bail!("only x86-64 (AVX2 + FMA) is measured by this example")
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    if !(cli.gmac > 0.0 && cli.within_ms > 0.0) {
        bail!("--gmac and --within-ms must be positive");
    }
    let machine = hde_benches::measure::machine();
    let peak = peak_gmac_per_s(cli.rounds)?;
    let need = cli.gmac / (cli.within_ms / 1e3);
    println!(
        "{} × {}, load {:.2}: one core's fp32 FMA ceiling {peak:.1} GMAC/s (best of {} rounds)",
        machine.cores, machine.cpu, machine.load_1m, cli.rounds
    );
    println!(
        "{} GMAC within {} ms needs {need:.1} GMAC/s = {:.2} × that ceiling; at the ceiling it takes {:.1} ms",
        cli.gmac,
        cli.within_ms,
        need / peak,
        cli.gmac / peak * 1e3
    );
    Ok(())
}

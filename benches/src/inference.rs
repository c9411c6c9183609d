//! Batch-1 inference through ONNX Runtime, exactly as the `infer` stage
//! calls it ([`HeadingModel::run`] on a borrowed 3×192×192 tensor).

use std::path::Path;

use hde_model::heading::{HeadingModel, ModelError};
use hde_shm_types::CROP_TENSOR_LEN;
use serde::Serialize;

use crate::measure::{process_cpu_ns, Distribution};

/// One model at one thread count.
#[derive(Debug, Clone, Serialize)]
pub struct InferResult {
    /// Label (file stem).
    pub model: String,
    /// Model file size, bytes.
    pub bytes: u64,
    /// ONNX Runtime intra-op threads.
    pub threads: usize,
    /// Runs measured.
    pub runs: usize,
    /// Latency of one run, µs.
    pub latency_us: Distribution,
    /// CPU time per run (all threads), µs.
    pub cpu_us_per_run: f64,
}

/// Loads `path` with `threads` threads and times `runs` runs after
/// `warmup` unrecorded ones, on a fixed pseudo-random crop.
pub fn measure(
    ort: &Path,
    path: &Path,
    threads: usize,
    runs: usize,
    warmup: usize,
) -> Result<InferResult, ModelError> {
    let mut model = HeadingModel::load(ort, path, threads)?;
    let crop: Vec<f32> = (0..CROP_TENSOR_LEN)
        .map(|i| ((i * 2_654_435_761) % 1000) as f32 / 500.0 - 1.0)
        .collect();
    for _ in 0..warmup {
        model.run(&crop)?;
    }
    let cpu0 = process_cpu_ns();
    let mut lat = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t = std::time::Instant::now();
        std::hint::black_box(model.run(std::hint::black_box(&crop))?);
        lat.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let cpu = process_cpu_ns().saturating_sub(cpu0);
    Ok(InferResult {
        model: path
            .file_stem()
            .map_or_else(String::new, |s| s.to_string_lossy().into_owned()),
        bytes: std::fs::metadata(path).map_or(0, |m| m.len()),
        threads,
        runs,
        latency_us: Distribution::of(&lat),
        cpu_us_per_run: cpu as f64 / 1e3 / runs.max(1) as f64,
    })
}

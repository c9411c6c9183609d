//! Benchmarks of hde: criterion kernels in `benches/`, reports in
//! `REPORT.md`. This library holds nothing of its own yet; it exists so the
//! benchmarks are a workspace member that builds (and cannot rot) in CI.

//! Measuring helpers: latency distributions, CPU time, per-process
//! resources (`hde_daemon::procfs`), shared memory of an instance.

use std::path::Path;

use serde::Serialize;

/// Summary of a sample of durations (or any values), in the caller's unit.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Distribution {
    /// Values.
    pub n: usize,
    /// Smallest.
    pub min: f64,
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
    /// Mean.
    pub mean: f64,
}

impl Distribution {
    /// The distribution of `v` (nearest-rank percentiles; all zero if empty).
    pub fn of(v: &[f64]) -> Distribution {
        if v.is_empty() {
            return Distribution::default();
        }
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        Distribution {
            n: s.len(),
            min: s[0],
            p50: quantile_sorted(&s, 0.5),
            p90: quantile_sorted(&s, 0.9),
            p99: quantile_sorted(&s, 0.99),
            max: s[s.len() - 1],
            mean: s.iter().sum::<f64>() / s.len() as f64,
        }
    }
}

/// Nearest-rank quantile of sorted, non-empty `s`.
pub fn quantile_sorted(s: &[f64], q: f64) -> f64 {
    let rank = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len());
    s[rank - 1]
}

/// CPU time (user + system) of this process, ns.
pub fn process_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0;
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

pub use hde_daemon::procfs::{children, cpu_seconds, fd_count, resident, Resident};

/// Shared memory of an iceoryx2 domain: files in `/dev/shm` whose names
/// start with `iceoryx2_prefix`, as (apparent bytes, allocated bytes).
pub fn shm_usage(iceoryx2_prefix: &str) -> (u64, u64) {
    shm_usage_in(Path::new("/dev/shm"), iceoryx2_prefix)
}

fn shm_usage_in(dir: &Path, prefix: &str) -> (u64, u64) {
    use std::os::unix::fs::MetadataExt;
    let Ok(rd) = std::fs::read_dir(dir) else {
        return (0, 0);
    };
    rd.flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .filter_map(|e| e.metadata().ok())
        .fold((0, 0), |(len, alloc), m| {
            (len + m.len(), alloc + m.blocks() * 512)
        })
}

/// Removes what is left in `/dev/shm` of a private iceoryx2 domain
/// (iceoryx2 keeps one management segment per domain). Call only when no
/// process uses the domain any more.
pub fn remove_domain(iceoryx2_prefix: &str) {
    if iceoryx2_prefix.is_empty() {
        return;
    }
    if let Ok(rd) = std::fs::read_dir("/dev/shm") {
        for e in rd.flatten() {
            if e.file_name().to_string_lossy().starts_with(iceoryx2_prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// Makes the child get SIGTERM when this process dies (however it dies),
/// so an interrupted benchmark never leaves a pipeline running.
pub fn stop_with_parent(cmd: &mut std::process::Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: prctl is async-signal-safe; nothing else runs between fork
    // and exec.
    unsafe {
        cmd.pre_exec(|| {
            nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM)?;
            Ok(())
        });
    }
}

/// The `hde` binary beside the running harness (`target/release/`), or
/// `explicit` if given.
pub fn hde_binary(explicit: Option<&Path>) -> Result<std::path::PathBuf, String> {
    if let Some(p) = explicit {
        return Ok(p.to_owned());
    }
    let exe = std::env::current_exe().map_err(|e| format!("cannot locate this harness: {e}"))?;
    let p = exe.with_file_name("hde");
    if p.is_file() {
        Ok(p)
    } else {
        Err(format!(
            "{} not found: build it first (`make build`) or pass --hde",
            p.display()
        ))
    }
}

/// The current UTC date and time, for reports (from `date`, which every
/// machine of this kind has).
pub fn utc_date() -> String {
    std::process::Command::new("date")
        .args(["-u", "+%Y-%m-%d %H:%M UTC"])
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_owned())
        .unwrap_or_default()
}

/// The machine, for reports: CPU model, cores, load average, kernel.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// `model name` of the first CPU.
    pub cpu: String,
    /// Online cores.
    pub cores: usize,
    /// 1-minute load average when the run started.
    pub load_1m: f64,
    /// Kernel release.
    pub kernel: String,
    /// The vector extensions that decide ONNX Runtime's kernels, as
    /// `avx2 fma, no avx512f avx512_vnni avx_vnni` (x86) or the CPU's
    /// `Features` line (arm64).
    pub flags: String,
}

/// Which of the extensions ONNX Runtime's CPU kernels pick between the
/// `flags` line of `/proc/cpuinfo` has, and which it lacks.
pub fn vector_flags(cpuinfo: &str) -> String {
    let line = cpuinfo
        .lines()
        .find_map(|l| {
            l.strip_prefix("flags")
                .or_else(|| l.strip_prefix("Features"))
        })
        .map(|v| v.trim_start_matches([' ', '\t', ':']))
        .unwrap_or_default();
    let have: Vec<&str> = line.split_whitespace().collect();
    if !have.contains(&"sse2") {
        return line.to_owned();
    }
    let wanted = [
        "avx2",
        "fma",
        "avx512f",
        "avx512_vnni",
        "avx_vnni",
        "amx_int8",
    ];
    let (yes, no): (Vec<&str>, Vec<&str>) = wanted.into_iter().partition(|f| have.contains(f));
    match (yes.is_empty(), no.is_empty()) {
        (_, true) => yes.join(" "),
        (true, false) => format!("no {}", no.join(" ")),
        (false, false) => format!("{}, no {}", yes.join(" "), no.join(" ")),
    }
}

/// Reads [`Machine`].
pub fn machine() -> Machine {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let cpu = cpuinfo
        .lines()
        .find_map(|l| l.strip_prefix("model name"))
        .map(|v| v.trim_start_matches([' ', '\t', ':']).to_owned())
        .unwrap_or_else(|| "unknown".into());
    let load_1m = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0.0);
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .map(|s| s.trim().to_owned())
        .unwrap_or_default();
    Machine {
        flags: vector_flags(&cpuinfo),
        cpu,
        cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
        load_1m,
        kernel,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        let d = Distribution::of(&v);
        assert_eq!(
            (d.n, d.min, d.p50, d.p90, d.p99, d.max),
            (100, 1.0, 50.0, 90.0, 99.0, 100.0)
        );
        assert!((d.mean - 50.5).abs() < 1e-12);
        assert_eq!(Distribution::of(&[]).n, 0);
    }

    #[test]
    fn vector_flags_say_what_is_there_and_what_is_not() {
        let x86 = "model name : AMD EPYC\nflags : fpu sse2 avx fma avx2 bmi2\n";
        assert_eq!(
            vector_flags(x86),
            "avx2 fma, no avx512f avx512_vnni avx_vnni amx_int8"
        );
        let arm = "Features : fp asimd asimddp\n";
        assert_eq!(vector_flags(arm), "fp asimd asimddp");
    }

    #[test]
    fn own_cpu_clock_moves() {
        let t0 = process_cpu_ns();
        let burn: u64 = (0..5_000_000u64).map(std::hint::black_box).sum();
        assert!(burn > 0 && process_cpu_ns() > t0);
    }

    #[test]
    fn shm_usage_sums_files_of_the_prefix_only() {
        let dir = std::env::temp_dir().join(format!("hde-bench-shm-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("pfx_a"), vec![1u8; 10_000]).unwrap();
        std::fs::write(dir.join("pfx_b"), vec![1u8; 5_000]).unwrap();
        std::fs::write(dir.join("other"), vec![1u8; 7_000]).unwrap();
        let (len, alloc) = shm_usage_in(&dir, "pfx_");
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(len, 15_000);
        assert!(alloc >= 15_000);
    }
}

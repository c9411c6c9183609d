//! What `/proc` says about a process: CPU time, resident memory, children,
//! open file descriptors. Used by `hde status` / `hde top` and by the
//! benchmark and soak harnesses, so all of them read the same fields the
//! same way.

use serde::Serialize;

/// `utime + stime` of `pid` in clock ticks, from `/proc/<pid>/stat`.
pub fn cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // "pid (comm) state ppid …": comm may hold spaces; fields after ')'
    // start with state (field 3), utime is field 14, stime field 15.
    let (_, rest) = stat.rsplit_once(')')?;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: u64 = f.get(11)?.parse().ok()?;
    let stime: u64 = f.get(12)?.parse().ok()?;
    Some(utime + stime)
}

/// Clock ticks per second of the `/proc/<pid>/stat` times.
pub fn ticks_per_second() -> f64 {
    // SAFETY: sysconf only reads a constant of the running system.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 {
        t as f64
    } else {
        100.0
    }
}

/// User + system CPU seconds of `pid` so far.
pub fn cpu_seconds(pid: u32) -> Option<f64> {
    cpu_ticks(pid).map(|t| t as f64 / ticks_per_second())
}

/// Resident memory of a process, bytes (from `/proc/<pid>/status`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Resident {
    /// VmRSS: everything resident.
    pub total: u64,
    /// RssAnon: the process's own heap and stacks.
    pub anon: u64,
    /// RssFile: mapped files (binary, libraries, the model).
    pub file: u64,
    /// RssShmem: shared memory pages it has touched (iceoryx2 segments).
    pub shmem: u64,
}

/// Resident memory of `pid`.
pub fn resident(pid: u32) -> Option<Resident> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let kb = |key: &str| -> u64 {
        s.lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            .map_or(0, |k| k * 1024)
    };
    Some(Resident {
        total: kb("VmRSS:"),
        anon: kb("RssAnon:"),
        file: kb("RssFile:"),
        shmem: kb("RssShmem:"),
    })
}

/// Open file descriptors of `pid`.
pub fn fd_count(pid: u32) -> Option<u64> {
    std::fs::read_dir(format!("/proc/{pid}/fd"))
        .ok()
        .map(|rd| rd.count() as u64)
}

/// Children of `pid` with their command lines, by pid.
pub fn children(pid: u32) -> Vec<(u32, String)> {
    let Ok(rd) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for e in rd.flatten() {
        let Ok(child) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{child}/stat")) else {
            continue;
        };
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().nth(1))
            .and_then(|p| p.parse::<u32>().ok());
        if ppid == Some(pid) {
            let cmd = std::fs::read(format!("/proc/{child}/cmdline"))
                .map(|b| {
                    b.split(|&c| c == 0)
                        .map(|a| String::from_utf8_lossy(a).into_owned())
                        .collect::<Vec<_>>()
                        .join(" ")
                })
                .unwrap_or_default();
            out.push((child, cmd.trim().to_owned()));
        }
    }
    out.sort();
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    #[test]
    fn reads_this_process_cpu_memory_and_descriptors() {
        let me = std::process::id();
        let t0 = cpu_ticks(me).expect("own /proc/<pid>/stat");
        // Burn a little CPU so the counter moves.
        let mut x = 0u64;
        let start = Instant::now();
        while start.elapsed() < Duration::from_millis(100) {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
        }
        std::hint::black_box(x);
        assert!(cpu_ticks(me).unwrap() >= t0);
        assert!(cpu_seconds(me).unwrap() >= t0 as f64 / ticks_per_second());
        let r = resident(me).expect("own /proc/<pid>/status");
        assert!(
            r.total > 1 << 20 && r.anon > 0 && r.total >= r.anon,
            "{r:?}"
        );
        assert!(fd_count(me).unwrap() >= 3, "stdin, stdout, stderr at least");
        assert_eq!(cpu_ticks(u32::MAX), None);
        assert_eq!(resident(u32::MAX), None);
    }

    #[test]
    fn a_spawned_child_is_listed_with_its_command_line() {
        let mut c = std::process::Command::new("sleep")
            .arg("5")
            .spawn()
            .unwrap();
        // The child's command line appears once its exec has replaced the
        // forked image; on a loaded machine that can lag the spawn.
        let deadline = Instant::now() + Duration::from_secs(10);
        let kids = loop {
            let kids = children(std::process::id());
            let listed = kids.iter().any(|(p, cmd)| *p == c.id() && cmd == "sleep 5");
            if listed || Instant::now() > deadline {
                break kids;
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        let _ = c.kill();
        let _ = c.wait();
        assert!(
            kids.iter().any(|(p, cmd)| *p == c.id() && cmd == "sleep 5"),
            "{kids:?}"
        );
    }
}

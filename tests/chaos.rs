//! Chaos: while the pipeline runs at 60 fps, SIGKILL a random stage over and
//! over. After every kill poses must resume within 500 ms, the client must
//! see the gap as staleness, every pose must be internally consistent (no
//! sample read half-written), the supervisor's restart count must equal the
//! kills, and nothing of the instance may be left after the stop.
//!
//! `make test` runs 6 kills; `make chaos` runs 50 (`HDE_CHAOS_KILLS`), with a
//! seed from `HDE_CHAOS_SEED` (printed, so a failure can be replayed).

use std::time::{Duration, Instant};

use hde_client::{Health, Pose, PoseSubscriber};
use hde_integration_tests::{last_json_line, signal, wait_with_timeout, Instance};
use hde_shm_types::{monotonic_ns, Stage};
use nix::sys::signal::Signal;

const STAGES: [&str; 4] = ["capture", "crop", "infer", "raycast"];

/// The resume bound of the issue.
const RESUME_BOUND: Duration = Duration::from_millis(500);

fn env_u64(key: &str, default: u64) -> u64 {
    std::env::var(key)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// splitmix64: a small, seedable, dependency-free generator.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// What a half-written or mixed-up sample would break: the stage stamps
/// are in pipeline order, the numbers are finite and plausible, the box is
/// a box.
fn assert_consistent(p: &Pose) {
    let d = &p.meta.done_ns;
    let (c, cr, inf, rc) = (
        d[Stage::Capture.index()],
        d[Stage::Crop.index()],
        d[Stage::Infer.index()],
        d[Stage::Raycast.index()],
    );
    assert!(
        p.meta.capture_ns <= c && c <= cr && cr <= inf && inf <= rc,
        "stage stamps out of order in seq {}: {:?} (capture_ns {})",
        p.meta.seq,
        d,
        p.meta.capture_ns
    );
    assert!(
        p.source_box.is_well_formed(),
        "seq {}: box {:?}",
        p.meta.seq,
        p.source_box
    );
    if p.is_valid() {
        assert!(
            p.x.is_finite() && p.y.is_finite() && p.theta_world.is_finite(),
            "seq {}: valid pose with non-finite numbers",
            p.meta.seq
        );
        assert!(
            p.x.abs() < 1e4
                && p.y.abs() < 1e4
                && p.theta_world.abs() <= std::f64::consts::PI + 1e-9,
            "seq {}: implausible pose ({}, {}, {})",
            p.meta.seq,
            p.x,
            p.y,
            p.theta_world
        );
    }
}

/// The client's poses, each checked for consistency and for a seq higher
/// than the last one taken.
struct Checked {
    client: PoseSubscriber,
    last_seq: Option<u64>,
    poses: u64,
}

impl Checked {
    fn next(&mut self, timeout: Duration) -> Option<Pose> {
        let p = self.client.wait_each(timeout).expect("client")?;
        assert_consistent(&p);
        if let Some(last) = self.last_seq {
            assert!(
                p.meta.seq > last,
                "seq went backwards: {} after {last}",
                p.meta.seq
            );
        }
        self.last_seq = Some(p.meta.seq);
        self.poses += 1;
        Some(p)
    }
}

#[test]
fn random_sigkills_at_60_fps_are_survived_with_bounded_gaps() {
    let kills = env_u64("HDE_CHAOS_KILLS", 6);
    let seed = env_u64("HDE_CHAOS_SEED", u64::from(std::process::id()));
    eprintln!("chaos: {kills} kills, HDE_CHAOS_SEED={seed}");
    let mut rng = Rng(seed);
    // The supervisor doubles a stage's back-off while it keeps dying within
    // 10 s (crash-loop protection); this test kills the same stage within
    // seconds on purpose, so the cap stays below the resume bound.
    let inst = Instance::new(
        "chaos",
        "[supervisor]\nrestart_backoff_min_ms = 50\nrestart_backoff_max_ms = 150\n\n\
         [source]\nfps = 60.0\n",
    );
    let mut run = inst.spawn_run(&[]);
    let mut client = Checked {
        client: inst
            .client_builder()
            // Well below the shortest possible gap (back-off 50 ms +
            // restart), so every gap is seen, even on a fast machine.
            .stale_after(Duration::from_millis(50))
            .create()
            .expect("client"),
        last_seq: None,
        poses: 0,
    };

    // Poses flow before the first kill.
    let t0 = Instant::now();
    while !client
        .next(Duration::from_millis(50))
        .is_some_and(|p| p.is_valid())
    {
        assert!(t0.elapsed() < Duration::from_secs(30), "no first pose");
    }
    let mut worst = (Duration::ZERO, "");
    let mut gaps = Vec::new();
    for k in 0..kills {
        let stage = STAGES[rng.below(STAGES.len() as u64) as usize];
        let pid = inst
            .wait_pid(stage, None, Duration::from_secs(10))
            .unwrap_or_else(|| panic!("{stage} not running before kill {k}"));
        // Let it run a random while: 50–500 ms.
        let settle = Instant::now() + Duration::from_millis(50 + rng.below(450));
        while Instant::now() < settle {
            client.next(Duration::from_millis(10));
        }
        let killed_at = monotonic_ns();
        let t_kill = Instant::now();
        signal(pid, Signal::SIGKILL);
        let mut saw_stale = false;
        let gap = loop {
            assert!(
                t_kill.elapsed() < Duration::from_secs(10),
                "kill {k}: no pose 10 s after killing {stage}"
            );
            if let Some(p) = client.next(Duration::from_millis(5)) {
                if p.is_valid() && p.meta.capture_ns > killed_at {
                    break t_kill.elapsed();
                }
            }
            if matches!(
                client.client.health(),
                Health::Stale { .. } | Health::PipelineDown { .. }
            ) {
                saw_stale = true;
            }
        };
        assert!(
            saw_stale,
            "kill {k}: the client never saw the {stage} gap as staleness"
        );
        if gap > worst.0 {
            worst = (gap, stage);
        }
        gaps.push(gap);
        eprintln!("kill {k}: {stage} (pid {pid}), poses resumed after {gap:?}");
    }
    gaps.sort();
    eprintln!(
        "chaos: {kills} kills survived, {} poses checked, median resume {:?}, worst {:?} ({})",
        client.poses,
        gaps.get(gaps.len() / 2).copied().unwrap_or_default(),
        worst.0,
        worst.1
    );
    drop(client);
    signal(run.id() as i32, Signal::SIGTERM);
    assert!(wait_with_timeout(&mut run, Duration::from_secs(20)).success());
    let s = last_json_line(&mut run);
    assert_eq!(s["restarts"], kills, "restart count: {s}");
    inst.assert_clean();
    assert!(
        worst.0 < RESUME_BOUND,
        "worst resume {:?} after killing {} (bound {RESUME_BOUND:?}); gaps {gaps:?}",
        worst.0,
        worst.1
    );
}

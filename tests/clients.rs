//! Slow and stuck planners: a client that reads slowly or not at all never
//! stalls the pipeline and does not make any process grow; what the slow
//! client missed is counted on its side (`PoseSubscriber::gaps`), and a
//! client that keeps up misses nothing the pipeline published.

use std::time::{Duration, Instant};

use hde_integration_tests::{last_json_line, signal, wait_with_timeout, Instance};
use nix::sys::signal::Signal;

fn rss_kb(pid: i32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmRSS:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        })
        .unwrap_or(0)
}

#[test]
fn slow_and_stuck_planners_do_not_stall_or_grow_the_pipeline() {
    let inst = Instance::new("clients", "[source]\nfps = 30.0\n");
    let mut run = inst.spawn_run(&[]);
    let mut fast = inst.client();
    let mut slow = inst.client();
    let mut stuck = inst.client();
    // Poses flow.
    let t0 = Instant::now();
    while fast.wait_each(Duration::from_millis(50)).unwrap().is_none() {
        assert!(t0.elapsed() < Duration::from_secs(30), "no first pose");
    }
    let _ = slow.latest().unwrap();
    let (fast_gaps0, slow_gaps0) = (fast.gaps(), slow.gaps());
    let raycast = inst
        .wait_pid("raycast", None, Duration::from_secs(5))
        .expect("raycast");
    let rss_before = rss_kb(raycast);
    let (mut fast_n, mut slow_n) = (0u64, 0u64);
    let start = Instant::now();
    let mut next_slow = start;
    while start.elapsed() < Duration::from_secs(4) {
        if fast.wait_each(Duration::from_millis(5)).unwrap().is_some() {
            fast_n += 1;
        }
        // One read a second against 30 poses a second: 30 frames per read,
        // more than its queue of 16.
        if Instant::now() >= next_slow {
            next_slow += Duration::from_millis(1000);
            if slow.wait_each(Duration::ZERO).unwrap().is_some() {
                slow_n += 1;
            }
        }
    }
    let rss_after = rss_kb(raycast);
    while fast.wait_each(Duration::from_millis(20)).unwrap().is_some() {
        fast_n += 1;
    }
    let (fast_gaps, slow_gaps) = (fast.gaps() - fast_gaps0, slow.gaps() - slow_gaps0);
    // The stuck client's queue holds at most its buffer (+ history): the
    // rest was overwritten, not accumulated.
    let mut stuck_n = 0;
    while stuck.wait_each(Duration::ZERO).unwrap().is_some() {
        stuck_n += 1;
    }
    drop((fast, slow, stuck));
    signal(run.id() as i32, Signal::SIGTERM);
    assert!(wait_with_timeout(&mut run, Duration::from_secs(20)).success());
    let s = last_json_line(&mut run);
    eprintln!(
        "fast {fast_n} poses ({fast_gaps} gaps), slow {slow_n} read ({slow_gaps} missed), stuck {stuck_n} queued, raycast RSS {rss_before} -> {rss_after} kB, summary {s}"
    );
    // A client that blocked the pipeline would stop every pose; noise of a
    // shared machine only delays some. So: the fast reader keeps receiving
    // (at least half the frame rate), misses nothing the pipeline did not
    // drop itself, and the slow one's misses are its own, counted.
    let dropped = s["dropped"].as_u64().unwrap_or(u64::MAX);
    assert!(fast_n >= 60, "only {fast_n} poses in 4 s at 30 fps: {s}");
    assert_eq!(s["restarts"], 0, "{s}");
    assert!(
        fast_gaps <= dropped,
        "the fast client missed {fast_gaps} poses, the pipeline dropped {dropped}"
    );
    assert!(slow_n >= 3, "slow client read {slow_n}");
    assert!(
        slow_gaps >= fast_gaps + 16,
        "the slow client reports {slow_gaps} missed poses after {slow_n} reads 1 s apart"
    );
    assert!(stuck_n <= 17, "stuck client holds {stuck_n} poses");
    assert!(
        rss_after <= rss_before + 1024,
        "raycast grew from {rss_before} to {rss_after} kB while clients lagged"
    );
    inst.assert_clean();
}

#[test]
fn looking_at_the_health_between_reads_loses_no_pose() {
    let inst = Instance::new("clienthealth", "[source]\nfps = 30.0\n");
    let mut run = inst.spawn_run(&["--frames", "120"]);
    let mut c = inst.client();
    let mut seqs = Vec::new();
    let t0 = Instant::now();
    loop {
        match c.wait_each(Duration::from_millis(500)).unwrap() {
            Some(p) => seqs.push(p.meta.seq),
            None if run.try_wait().unwrap().is_some() => break,
            None => {}
        }
        // A planner's loop: read, look at the health, work. The first
        // reads are slow, so poses queue up while it looks.
        let _ = c.health();
        if seqs.len() <= 10 {
            std::thread::sleep(Duration::from_millis(100));
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "no end");
    }
    let s = last_json_line(&mut run);
    let dropped = s["dropped"].as_u64().unwrap_or(u64::MAX);
    assert!(seqs.len() >= 60, "{} poses: {s}", seqs.len());
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{seqs:?}");
    let missing = seqs[seqs.len() - 1] - seqs[0] + 1 - seqs.len() as u64;
    assert!(
        missing <= dropped,
        "wait_each skipped {missing} poses after health(), the pipeline dropped {dropped}: {seqs:?}"
    );
    drop(c);
    inst.assert_clean();
}

extern "C" fn note_signal(_: nix::libc::c_int) {}

#[test]
fn a_signal_during_a_planner_wait_is_not_an_error() {
    use nix::sys::pthread::{pthread_kill, pthread_self};
    use nix::sys::signal::{sigaction, SaFlags, SigAction, SigHandler, SigSet};
    // A handler without SA_RESTART, as a planner's own signal handling
    // would install: the listener's sleep returns EINTR. (A stop and
    // continue of the process does the same on Linux without a handler.)
    let action = SigAction::new(
        SigHandler::Handler(note_signal),
        SaFlags::empty(),
        SigSet::empty(),
    );
    // SAFETY: the handler does nothing, so it is async-signal-safe.
    unsafe { sigaction(Signal::SIGUSR2, &action) }.expect("sigaction");
    let inst = Instance::new("eintr", "");
    let builder = inst.client_builder();
    let (tx, rx) = std::sync::mpsc::channel();
    let waiter = std::thread::spawn(move || {
        let mut client = builder.create().expect("pose client");
        let _ = tx.send(pthread_self());
        let t0 = Instant::now();
        let r = client.wait(Duration::from_millis(1500));
        (r.map(|p| p.is_some()), t0.elapsed())
    });
    let thread = rx.recv().expect("waiter thread id");
    for _ in 0..5 {
        std::thread::sleep(Duration::from_millis(100));
        pthread_kill(thread, Signal::SIGUSR2).expect("pthread_kill");
    }
    let (result, waited) = waiter.join().expect("waiter");
    // No daemon publishes: the wait times out, having slept through the
    // interruptions, and says so without an error.
    assert!(matches!(result, Ok(false)), "{result:?}");
    assert!(
        waited >= Duration::from_millis(1500),
        "returned after {waited:?}"
    );
    inst.assert_clean();
}

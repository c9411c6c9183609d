//! The real-camera section of the report: decoded test-video frames
//! through detect, today's fp32 path against the defaults, same run.

use std::fmt::Write as _;

use super::Target;
use crate::measure::Machine;
use crate::realcam::{ConfigRun, InProcess, Quality, RealCamera};

fn ms(us: f64) -> String {
    format!("{:.1}", us / 1e3)
}

fn baseline_and_default(rc: &RealCamera) -> Option<(&ConfigRun, &ConfigRun)> {
    match rc.configs.as_slice() {
        [b, d, ..] => Some((b, d)),
        _ => None,
    }
}

/// The headline line.
pub fn headline(rc: &RealCamera) -> Vec<String> {
    let Some((b, d)) = baseline_and_default(rc) else {
        return Vec::new();
    };
    vec![format!(
        "real camera (`{}`, {} frames at {} fps through detect): capture → pose median {} ms, \
         p99 {} ms vs today's fp32 path {} / {} ms — **{:.2}×**",
        short(&rc.video),
        rc.frames,
        rc.fps,
        ms(d.latency_us.p50),
        ms(d.latency_us.p99),
        ms(b.latency_us.p50),
        ms(b.latency_us.p99),
        d.latency_us.p50 / b.latency_us.p50
    )]
}

fn short(path: &str) -> &str {
    path.rsplit('/').next().unwrap_or(path)
}

/// Whether `q` loses nothing against the baseline: as many persons found,
/// no more actor switches.
pub fn no_loss(q: &Quality) -> bool {
    q.persons_detected >= q.reference_detected && q.actor_switches <= q.reference_switches
}

/// The targets for the real camera, judged on this run.
pub fn targets(rc: &RealCamera) -> Vec<Target> {
    let Some((b, d)) = baseline_and_default(rc) else {
        return Vec::new();
    };
    let (l, q) = (&d.latency_us, &d.quality);
    let ratio = l.p50 / b.latency_us.p50;
    vec![
        Target {
            goal: "real camera: capture → pose median ≤ 10 ms".into(),
            measured: format!("{} ms", ms(l.p50)),
            met: l.p50 <= 10_000.0,
        },
        Target {
            goal: "real camera: capture → pose p99 ≤ 20 ms".into(),
            measured: format!("{} ms", ms(l.p99)),
            met: l.p99 <= 20_000.0,
        },
        Target {
            goal: "real camera: median ≤ 0.4× today's fp32 path, same run".into(),
            measured: format!("{ratio:.2}× ({} ms)", ms(b.latency_us.p50)),
            met: ratio <= 0.4,
        },
        Target {
            goal: "real camera: detector ≤ 8 ms per frame (the detect stage's CPU)".into(),
            measured: format!(
                "{} ms (today's: {} ms)",
                ms(d.detect_cpu_us_per_frame),
                ms(b.detect_cpu_us_per_frame)
            ),
            met: d.detect_cpu_us_per_frame <= 8_000.0,
        },
        Target {
            goal: "real camera: no fewer persons found, no more actor switches than today".into(),
            measured: format!(
                "{} persons ({}), {} switches ({})",
                q.persons_detected, q.reference_detected, q.actor_switches, q.reference_switches
            ),
            met: no_loss(q),
        },
    ]
}

fn steps_row(s: &mut String, name: &str, ip: &InProcess) {
    let t = &ip.steps_us;
    // The detector's time spread over every frame (it runs on some).
    let per_frame = t.detect.mean * ip.detected_frames as f64 / ip.frames.max(1) as f64;
    let _ = writeln!(
        s,
        "| {name} | {:.0} | {:.0} | {:.0} | {:.1} | {:.0} | {:.0} | {:.1} | {:.0} | {:.0} | {:.0} | {:.0} |",
        t.preprocess.p50,
        t.detector.p50,
        t.decode.p50,
        t.tracker.p50,
        t.crop.p50,
        t.infer.p50,
        t.raycast.p50,
        t.total.p50,
        t.total.p99,
        per_frame,
        ip.cpu_us_per_frame
    );
}

fn quality_row(s: &mut String, name: &str, q: &Quality) {
    let _ = writeln!(s, "{}", q.markdown_row(name));
}

/// The section.
pub fn section(s: &mut String, rc: &RealCamera, m: &Machine) {
    let _ = writeln!(
        s,
        "\n## 6. The real camera: `{}` through detect\n",
        short(&rc.video)
    );
    let rounds = rc.configs.first().map_or(0, |c| c.pipeline.len());
    let _ = writeln!(
        s,
        "Its first {} frames ({}×{}), decoded once by GStreamer and replayed as PPM files \
         through `hde run` at {} fps (an `images:` source: `capture_ns` is the instant a frame \
         was read, so no decoder is measured), with `deploy/vtest.toml`'s camera, thresholds, \
         tracker and heading model. Today's fp32 path is the baseline; the configurations ran \
         in turn, {rounds} rounds, and the latencies pool every round's poses after a 2 s \
         warm-up. CPU: {} ({}). *Detect CPU per frame*: the detect stage's CPU time over the \
         frames it handled.\n",
        rc.frames, rc.size.0, rc.size.1, rc.fps, m.cpu, m.flags
    );
    let Some((b, _)) = baseline_and_default(rc) else {
        return;
    };
    let _ = writeln!(
        s,
        "| configuration | settings | poses / frames | median ms | p90 ms | p99 ms | max ms | rounds' medians ms | × today | detect CPU ms/frame |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    for c in &rc.configs {
        let l = &c.latency_us;
        let medians: Vec<String> = c.pipeline.iter().map(|p| ms(p.latency_us.p50)).collect();
        let (poses, frames): (u64, u64) = c
            .pipeline
            .iter()
            .fold((0, 0), |(a, f), p| (a + p.poses_received, f + p.frames));
        let _ = writeln!(
            s,
            "| {} | {} | {poses} / {frames} | {} | {} | {} | {} | {} | {:.2}× | {} |",
            c.name,
            c.settings,
            ms(l.p50),
            ms(l.p90),
            ms(l.p99),
            ms(l.max),
            medians.join(", "),
            l.p50 / b.latency_us.p50,
            ms(c.detect_cpu_us_per_frame)
        );
    }
    let _ = writeln!(
        s,
        "\nPer segment (last round; median µs, the receiving stage's own median work in \
         brackets): each segment is the hop into a stage plus its work.\n"
    );
    let names: Vec<&str> = rc.configs.iter().map(|c| c.name.as_str()).collect();
    let _ = writeln!(
        s,
        "| segment | {} |\n|---|{}",
        names.join(" | "),
        "---|".repeat(names.len())
    );
    let last = |c: &ConfigRun| c.pipeline.last().map(|p| p.segments.clone());
    if let Some(segs) = rc.configs.first().and_then(last) {
        for (k, seg) in segs.iter().enumerate() {
            let cells: Vec<String> = rc
                .configs
                .iter()
                .map(|c| {
                    last(c)
                        .and_then(|v| v.get(k).cloned())
                        .map_or(String::new(), |x| {
                            format!("{:.0} ({:.0})", x.p50_us, x.work_p50_us.unwrap_or(0.0))
                        })
                })
                .collect();
            let _ = writeln!(s, "| {} | {} |", seg.name, cells.join(" | "));
        }
    }
    let _ = writeln!(
        s,
        "\nIn one process (the same frames back to back, every frame, in order), each step's \
         median µs; *detector per frame*: its mean time over every frame (it runs on some); \
         the rows below the defaults are the other levers (decision 0011).\n"
    );
    let _ = writeln!(
        s,
        "| configuration | pre-processing | detector run | decoding + NMS | tracker | crop | heading | raycast | frame → pose p50 | p99 | detector per frame | CPU per frame |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for c in &rc.configs {
        steps_row(s, &c.name, &c.in_process);
    }
    for (name, ip, _) in &rc.levers {
        steps_row(s, name, ip);
    }
    let _ = writeln!(
        s,
        "\nDetection quality against today's detector on the same frames (in one process; \
         *matched*: box for box at IoU ≥ 0.5; the baseline's own figure in brackets; actor \
         switches as the summary's `track_switches`).\n"
    );
    let _ = writeln!(
        s,
        "| configuration | persons detected | matched | person boxes published | matched | person tracks | actor switches | poses |\n|---|---|---|---|---|---|---|---|"
    );
    for c in &rc.configs {
        quality_row(s, &c.name, &c.quality);
    }
    for (name, _, q) in &rc.levers {
        quality_row(s, name, q);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::e2e::PipelineResult;
    use crate::measure::Distribution;
    use crate::realcam::Steps;

    fn run(name: &str, p50: f64, detect_cpu: f64, q: Quality) -> ConfigRun {
        let latency = Distribution::of(&[p50 * 0.9, p50, p50, p50 * 1.5]);
        ConfigRun {
            name: name.into(),
            settings: "s".into(),
            pipeline: vec![PipelineResult {
                fps: 10.0,
                frames: 4,
                poses_received: 4,
                missing: 0,
                dropped: 0,
                restarts: 0,
                pace: 1.0,
                latency_us: latency,
                segments: Vec::new(),
                processes: Vec::new(),
                shm_bytes: (0, 0),
                samples_us: Vec::new(),
            }],
            latency_us: latency,
            detect_cpu_us_per_frame: detect_cpu,
            in_process: InProcess {
                name: name.into(),
                frames: 4,
                detected_frames: 4,
                steps_us: Steps::default(),
                cpu_us_per_frame: 1.0,
                found: Vec::new(),
            },
            quality: q,
        }
    }

    #[test]
    fn the_real_camera_targets_are_judged_on_the_default_against_the_baseline() {
        let same = Quality {
            persons_detected: 10,
            reference_detected: 10,
            actor_switches: 2,
            reference_switches: 2,
            ..Default::default()
        };
        let fewer = Quality {
            persons_detected: 9,
            ..same.clone()
        };
        let rc = RealCamera {
            video: ".deps/media/vtest.avi".into(),
            frames: 4,
            size: (768, 576),
            fps: 10.0,
            configs: vec![
                run("today", 36_000.0, 29_000.0, same.clone()),
                run("default", 6_000.0, 9_000.0, fewer),
            ],
            levers: Vec::new(),
        };
        let t = targets(&rc);
        let get = |g: &str| t.iter().find(|t| t.goal.contains(g)).unwrap();
        assert!(get("median ≤ 10 ms").met && get("median ≤ 10 ms").measured == "6.0 ms");
        assert!(get("p99 ≤ 20 ms").met);
        assert!(get("0.4×").met && get("0.4×").measured.starts_with("0.17×"));
        assert!(!get("8 ms per frame").met);
        assert!(!get("no fewer persons").met);
        assert!(headline(&rc)[0].contains("**0.17×**"));
        let mut s = String::new();
        section(&mut s, &rc, &crate::measure::machine());
        assert!(s.contains("| default | s | 4 / 4 | 6.0 |"), "{s}");
    }
}

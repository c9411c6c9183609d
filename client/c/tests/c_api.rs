//! The C API from C: `examples/planner.c`, built with `cc` against
//! `include/hde_client.h` once with `libhde_client_c.so` and once with
//! `libhde_client_c.a`, receives every pose of `hde run --frames 600` in
//! order in both builds; and the C compiler's sizes, alignments and field
//! offsets of the header's payloads are the ones `hde contract --json`
//! derives from the Rust types.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use hde_integration_tests::{target_dir, wait_with_timeout, Instance};
use serde_json::Value;

const FRAMES: u64 = 600;

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The library file `name` of this crate's build; panics with how to make it.
fn library(name: &str) -> PathBuf {
    let p = target_dir().join(name);
    assert!(
        p.is_file(),
        "{} is missing: `cargo build --release -p hde-client-c`",
        p.display()
    );
    p
}

/// `cc` of `source` into `out` with the header, and `link` arguments.
fn cc(source: &Path, out: &Path, link: &[String]) {
    let status = Command::new("cc")
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-O2", "-I"])
        .arg(crate_dir().join("include"))
        .arg(source)
        .arg("-o")
        .arg(out)
        .args(link)
        .status()
        .expect("run cc");
    assert!(status.success(), "cc {} failed", source.display());
}

struct Scratch(PathBuf);
impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn scratch(tag: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("hde-c-api-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

/// Starts a planner and waits until its subscriber exists.
fn start_planner(exe: &Path, inst: &Instance) -> (Child, BufReader<std::process::ChildStdout>) {
    let mut child = Command::new(exe)
        .args([&inst.prefix, &inst.iox_prefix])
        .stdout(Stdio::piped())
        .spawn()
        .expect("start the C planner");
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "waiting for poses");
    (child, out)
}

#[test]
fn the_c_planner_gets_every_pose_in_order_with_the_shared_and_the_static_library() {
    let dir = scratch("planner");
    let example = crate_dir().join("examples/planner.c");
    let shared = dir.0.join("planner-shared");
    let lib_dir = library("libhde_client_c.so")
        .parent()
        .unwrap()
        .to_path_buf();
    cc(
        &example,
        &shared,
        &[
            format!("-L{}", lib_dir.display()),
            format!("-Wl,-rpath,{}", lib_dir.display()),
            "-lhde_client_c".into(),
        ],
    );
    let fixed = dir.0.join("planner-static");
    // The system libraries the Rust standard library and iceoryx2 need
    // (`cargo rustc -- --print native-static-libs`).
    let mut link = vec![library("libhde_client_c.a").display().to_string()];
    link.extend(
        [
            "-lgcc_s",
            "-lutil",
            "-lrt",
            "-lpthread",
            "-lm",
            "-ldl",
            "-lc",
        ]
        .map(String::from),
    );
    cc(&example, &fixed, &link);

    let inst = Instance::new("capi", "");
    let planners = [start_planner(&shared, &inst), start_planner(&fixed, &inst)];
    let (summary, _) = inst.run_frames(FRAMES, &[]);
    // The pipeline may drop a frame when the machine is loaded (it keeps
    // up by dropping, and counts it); the planners must get every pose it
    // made, in order.
    let made = summary["poses"].as_u64().unwrap_or_default();
    assert_eq!(summary["frames"].as_u64(), Some(FRAMES), "{summary}");
    assert!(made >= FRAMES * 9 / 10, "{summary}");
    for (mut child, mut out) in planners {
        let status = wait_with_timeout(&mut child, Duration::from_secs(30));
        assert!(status.success(), "planner exited {status}");
        let mut text = String::new();
        out.read_to_string(&mut text).unwrap();
        let seqs: Vec<u64> = text
            .lines()
            .map(|l| l.split_whitespace().next().unwrap().parse().unwrap())
            .collect();
        assert_eq!(seqs.len() as u64, made, "poses missing: {summary}");
        assert!(
            seqs.windows(2).all(|w| w[0] < w[1]) && seqs.iter().all(|&s| s < FRAMES),
            "poses out of order: {seqs:?}"
        );
        assert!(
            text.lines().all(|l| l.contains(" x ")),
            "an invalid pose: {text}"
        );
    }
    inst.assert_clean_within(Duration::from_secs(5));
}

#[test]
fn the_headers_layout_is_the_contracts() {
    let dir = scratch("layout");
    let exe = dir.0.join("layout");
    cc(&crate_dir().join("tests/layout.c"), &exe, &[]);
    let c: Value = serde_json::from_slice(&Command::new(&exe).output().unwrap().stdout).unwrap();
    let inst = Instance::new("capilayout", "");
    let out = inst
        .hde(&["contract", "--json"])
        .output()
        .expect("hde contract");
    assert!(out.status.success());
    let contract: Value = serde_json::from_slice(&out.stdout).unwrap();
    for name in ["FrameMeta", "PixelBox", "ActorPose"] {
        let rust = contract["types"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["name"] == name)
            .unwrap();
        let ours = &c[name];
        assert_eq!(
            (&ours["size"], &ours["align"]),
            (&rust["size"], &rust["align"]),
            "{name}"
        );
        let fields = rust["fields"].as_array().unwrap();
        assert_eq!(
            fields.len(),
            ours["fields"].as_object().unwrap().len(),
            "{name}: fields"
        );
        for f in fields {
            // `class` is a C++ keyword: cbindgen calls it `class_`.
            let c_name = match f["name"].as_str().unwrap() {
                "class" => "class_",
                n => n,
            };
            assert_eq!(ours["fields"][c_name], f["offset"], "{name}.{c_name}");
        }
    }
}

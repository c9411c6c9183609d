//! `deploy/install.sh` into a temporary root (DESTDIR): the layout the
//! daemon searches, idempotence, an edited config kept, `--uninstall`, and
//! the unit checked by `systemd-analyze verify` and `security`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use hde_integration_tests::{hde, repo_root, Instance};

fn install(dest: &Path, prefix: &str, args: &[&str]) -> Output {
    let out = Command::new(repo_root().join("deploy/install.sh"))
        .args(args)
        .env("DESTDIR", dest)
        .env("PREFIX", prefix)
        .env("HDE_BIN", hde())
        .output()
        .expect("run deploy/install.sh");
    assert!(
        out.status.success(),
        "install.sh {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn files_under(root: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                found.push(p.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    found.sort();
    found
}

fn temp_root(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hde-install-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn install_is_complete_idempotent_keeps_an_edited_config_and_uninstalls() {
    let dest = temp_root("local");
    install(&dest, "/usr/local", &[]);
    let expected: Vec<PathBuf> = [
        "etc/hde/hde.toml",
        "usr/local/bin/hde",
        "usr/local/lib/hde/ONNXRUNTIME-LICENSE",
        "usr/local/lib/hde/ONNXRUNTIME-ThirdPartyNotices.txt",
        "usr/local/lib/hde/libonnxruntime.so.1.31.1",
        "usr/local/lib/systemd/system/hde.service",
        "usr/local/lib/sysusers.d/hde.conf",
        "usr/local/lib/tmpfiles.d/hde.conf",
        "usr/local/share/doc/hde/README.md",
        "usr/local/share/hde/models/heading-mobilenet-a025.md",
        "usr/local/share/hde/models/heading-mobilenet-a025.onnx",
        "usr/local/share/hde/models/ssd-mobilenetv2-oidv4.LICENSE",
        "usr/local/share/hde/models/ssd-mobilenetv2-oidv4.onnx",
    ]
    .iter()
    .map(PathBuf::from)
    .collect();
    assert_eq!(files_under(&dest), expected);
    let bin = dest.join("usr/local/bin/hde");
    let mode = std::os::unix::fs::PermissionsExt::mode(&bin.metadata().unwrap().permissions());
    assert_eq!(mode & 0o777, 0o755);
    let conf = dest.join("etc/hde/hde.toml");
    assert_eq!(
        std::fs::read(&conf).unwrap(),
        std::fs::read(repo_root().join("deploy/hde.toml")).unwrap()
    );
    let unit =
        std::fs::read_to_string(dest.join("usr/local/lib/systemd/system/hde.service")).unwrap();
    assert!(
        unit.contains("ExecStart=/usr/local/bin/hde run --quiet --config /etc/hde/hde.toml"),
        "{unit}"
    );

    // The installed config is valid, and the installed binary finds the
    // library and the model beside itself (run from /, away from the
    // repository's .deps/ and models/).
    let out = Command::new(&bin)
        .args(["config", "check"])
        .arg(&conf)
        .output()
        .unwrap();
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "ok", "{out:?}");
    let inst = Instance::new("installed", "");
    let out = Command::new(&bin)
        .args(["run", "--quiet", "--frames", "20", "--config"])
        .arg(&inst.config)
        .current_dir("/")
        .env_remove("HDE_MODEL")
        .env_remove("HDE_ORT_LIB")
        .env_remove("HDE_CONFIG_TOML")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "installed hde run failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Found beside the executable: <bin>/../lib/hde, <bin>/../share/hde/models.
    let stderr = String::from_utf8_lossy(&out.stderr);
    let bindir = dest.join("usr/local/bin").display().to_string();
    let model = format!("model={bindir}/../share/hde/models/heading-mobilenet-a025.onnx");
    let runtime = format!("runtime={bindir}/../lib/hde/libonnxruntime.so.1.31.1");
    assert!(
        stderr.contains(&model) && stderr.contains(&runtime),
        "not the installed library and model: {stderr}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().last().unwrap()).unwrap();
    assert_eq!(summary["frames"], 20, "{summary}");
    inst.assert_clean();

    // Again: nothing to do, nothing touched.
    let mtime = |p: &Path| p.metadata().unwrap().modified().unwrap();
    let before: Vec<_> = expected.iter().map(|p| mtime(&dest.join(p))).collect();
    let out = install(&dest, "/usr/local", &[]);
    assert_eq!(
        String::from_utf8_lossy(&out.stderr),
        "",
        "second install did something"
    );
    let after: Vec<_> = expected.iter().map(|p| mtime(&dest.join(p))).collect();
    assert_eq!(before, after);

    // An edited config is kept; the new default goes beside it.
    let edited = format!("{}\n[source]\nfps = 15.0\n", "# edited by the operator");
    std::fs::write(&conf, &edited).unwrap();
    let out = install(&dest, "/usr/local", &[]);
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(said.contains("hde.toml.new"), "{said}");
    assert_eq!(std::fs::read_to_string(&conf).unwrap(), edited);
    assert_eq!(
        std::fs::read(dest.join("etc/hde/hde.toml.new")).unwrap(),
        std::fs::read(repo_root().join("deploy/hde.toml")).unwrap()
    );

    // Uninstall: everything goes but the edited config.
    install(&dest, "/usr/local", &["--uninstall"]);
    assert_eq!(files_under(&dest), [PathBuf::from("etc/hde/hde.toml")]);
    assert_eq!(std::fs::read_to_string(&conf).unwrap(), edited);
    // An unedited one goes too, with its folders.
    std::fs::remove_file(&conf).unwrap();
    install(&dest, "/usr/local", &[]);
    install(&dest, "/usr/local", &["--uninstall"]);
    assert_eq!(files_under(&dest), Vec::<PathBuf>::new());
    assert!(!dest.join("etc/hde").exists() && !dest.join("usr/local/lib/hde").exists());
    std::fs::remove_dir_all(&dest).unwrap();
}

#[test]
fn another_prefix_puts_the_unit_in_etc_and_names_the_binary() {
    let dest = temp_root("opt");
    install(&dest, "/opt/hde", &[]);
    let unit = std::fs::read_to_string(dest.join("etc/systemd/system/hde.service")).unwrap();
    assert!(unit.contains("ExecStart=/opt/hde/bin/hde run"), "{unit}");
    assert!(
        unit.contains("file:///opt/hde/share/doc/hde/README.md"),
        "{unit}"
    );
    assert!(dest
        .join("opt/hde/lib/hde/libonnxruntime.so.1.31.1")
        .is_file());
    assert!(dest.join("etc/sysusers.d/hde.conf").is_file());
    install(&dest, "/opt/hde", &["--uninstall"]);
    assert_eq!(files_under(&dest), Vec::<PathBuf>::new());
    std::fs::remove_dir_all(&dest).unwrap();
}

/// `systemd-analyze verify` passes without a word on `unit`; returns its
/// overall exposure from `systemd-analyze security`.
fn verify_and_rate(unit: &Path) -> f64 {
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(unit)
        .output()
        .unwrap();
    assert!(
        out.status.success() && out.stderr.is_empty(),
        "systemd-analyze verify {}: {}",
        unit.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let out = Command::new("systemd-analyze")
        .args(["security", "--offline=yes", "--no-pager"])
        .arg(unit)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    text.lines()
        .find_map(|l| l.split("Overall exposure level for ").nth(1))
        .and_then(|r| r.split(':').nth(1))
        .and_then(|r| r.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no exposure level in:\n{text}"))
}

#[test]
fn the_unit_passes_systemd_analyze_verify_and_security() {
    let have = Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    // `make setup` (tools/ensure-system.sh) installs it: missing is a
    // broken setup, not a reason to skip.
    assert!(
        have,
        "systemd-analyze is not installed: run `make setup` (tools/ensure-system.sh installs systemd)"
    );
    let dest = temp_root("verify");
    install(&dest, "/usr/local", &[]);
    // verify needs ExecStart's binary to exist: point it at the staged one.
    let unit = std::fs::read_to_string(dest.join("usr/local/lib/systemd/system/hde.service"))
        .unwrap()
        .replace(
            "ExecStart=/usr/local/bin/hde",
            &format!("ExecStart={}", dest.join("usr/local/bin/hde").display()),
        );
    let dir = dest.join("verify");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("hde.service");
    std::fs::write(&path, unit).unwrap();
    let exposure = verify_and_rate(&path);
    eprintln!("systemd-analyze security: exposure {exposure}");
    // systemd's bands: 0.8 is "SAFE", 1.6 "OK".
    assert!(exposure < 1.0, "exposure {exposure}");
    // The network-camera drop-in, merged into the unit as systemd would,
    // still verifies and stays in the "OK" band.
    let dropin =
        std::fs::read_to_string(repo_root().join("deploy/hde-network-camera.conf")).unwrap();
    let extra: String = dropin
        .lines()
        .filter(|l| !l.is_empty() && !l.starts_with('#') && *l != "[Service]")
        .map(|l| format!("{l}\n"))
        .collect();
    let unit = std::fs::read_to_string(&path).unwrap();
    assert!(unit.contains("\n[Install]"));
    let net = dir.join("hde-net.service");
    std::fs::write(
        &net,
        unit.replace("\n[Install]", &format!("\n{extra}[Install]")),
    )
    .unwrap();
    let exposure = verify_and_rate(&net);
    eprintln!("with the network-camera drop-in: exposure {exposure}");
    assert!(exposure < 2.0, "exposure {exposure} with the drop-in");
    std::fs::remove_dir_all(&dest).unwrap();
}

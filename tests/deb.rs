//! The amd64 Debian package (`tools/deb.sh amd64`, what `make deb` builds)
//! made from the release binary `make build` already built, installed with
//! dpkg into a scratch root: its files, control fields and conffile, the
//! maintainer scripts (the user and /tmp/iceoryx2 made, nothing enabled or
//! started), the installed binary run from there, `systemd-analyze verify`
//! on the installed unit, and a purge.
//!
//! The scratch root is a real dpkg installation (`dpkg --root` with an
//! empty database), not `dpkg-deb -x`: dpkg itself records the files and
//! the conffile and runs the maintainer scripts. They run outside a chroot
//! (`--force-script-chrootless`, the root has no shell) with `DPKG_ROOT`
//! set, which they honour; `--force-depends` because the root holds none
//! of the libraries the package depends on (the binary runs against this
//! machine's).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use hde_integration_tests::{hde, repo_root, Instance};

fn run(cmd: &mut Command) -> Output {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn text(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// `make setup` (tools/ensure-system.sh) installs these: missing is a
/// broken setup, never a reason to skip.
fn require(tool: &str, package: &str) {
    let found = Command::new("sh")
        .args(["-c", &format!("command -v {tool}")])
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        found,
        "{tool} is not installed: run `make setup` (tools/ensure-system.sh installs Debian's {package})"
    );
}

fn dpkg(root: &Path) -> Command {
    let mut c = Command::new("dpkg");
    c.arg(format!("--root={}", root.display()))
        .args([
            "--force-script-chrootless",
            "--force-depends",
            "--force-not-root",
            "--log=/dev/null",
        ])
        .env_remove("DPKG_ROOT");
    c
}

fn scratch_root(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hde-deb-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    for sub in ["var/lib/dpkg/info", "var/lib/dpkg/updates"] {
        std::fs::create_dir_all(d.join(sub)).unwrap();
    }
    std::fs::write(d.join("var/lib/dpkg/status"), "").unwrap();
    d
}

const FILES: &[&str] = &[
    "/etc/hde/hde.toml",
    "/usr/bin/hde",
    "/usr/lib/hde/libonnxruntime.so.1.31.1",
    "/usr/lib/systemd/system/hde.service",
    "/usr/lib/sysusers.d/hde.conf",
    "/usr/lib/tmpfiles.d/hde.conf",
    "/usr/share/doc/hde/ONNXRUNTIME-LICENSE",
    "/usr/share/doc/hde/ONNXRUNTIME-ThirdPartyNotices.txt",
    "/usr/share/doc/hde/README.md",
    "/usr/share/doc/hde/changelog.gz",
    "/usr/share/doc/hde/copyright",
    "/usr/share/hde/models/heading-mobilenet-a025.md",
    "/usr/share/hde/models/heading-mobilenet-a025.onnx",
    "/usr/share/hde/models/ssd-mobilenetv2-oidv4.LICENSE",
    "/usr/share/hde/models/ssd-mobilenetv2-oidv4.onnx",
    "/usr/share/lintian/overrides/hde",
];

/// The maintainer scripts enable and start nothing: no `systemctl enable`,
/// `start`, `--now`, `deb-systemd-helper enable` or `deb-systemd-invoke
/// start` (`try-restart`, which starts nothing that is stopped, is allowed).
fn assert_enables_nothing(control: &Path) {
    for script in ["postinst", "prerm", "postrm"] {
        let body = std::fs::read_to_string(control.join(script)).unwrap();
        for line in body.lines().filter(|l| !l.trim_start().starts_with('#')) {
            let words: Vec<&str> = line.split_whitespace().collect();
            let calls = words.iter().any(|w| {
                matches!(
                    *w,
                    "systemctl" | "deb-systemd-helper" | "deb-systemd-invoke" | "service"
                )
            });
            let enables = words
                .iter()
                .any(|w| matches!(*w, "enable" | "start" | "--now" | "reenable" | "unmask"));
            assert!(
                !(calls && enables),
                "{script} enables or starts the service: {line}"
            );
        }
    }
}

#[test]
fn the_amd64_package_installs_into_a_scratch_root_and_its_unit_verifies() {
    require("dpkg-deb", "dpkg");
    require("dpkg-shlibdeps", "dpkg-dev");
    require("strip", "binutils");
    require("systemd-analyze", "systemd");
    let root = scratch_root("root");
    let out_dir = root.with_extension("out");
    let _ = std::fs::remove_dir_all(&out_dir);

    // Built from the release binary (no cargo build); zstd instead of the
    // shipped xz: the same files in 1.5 s instead of 104 s.
    let t0 = std::time::Instant::now();
    let built = run(Command::new(repo_root().join("tools/deb.sh"))
        .arg("amd64")
        .env("HDE_BIN", hde())
        .env("OUT", &out_dir)
        .env("COMPRESS", "-Zzstd -z3"));
    eprintln!("tools/deb.sh amd64: {:.1} s", t0.elapsed().as_secs_f64());
    let version = env!("CARGO_PKG_VERSION");
    let deb = PathBuf::from(text(&built).trim());
    assert_eq!(deb, out_dir.join(format!("hde_{version}_amd64.deb")));

    // The control fields.
    let field = |name: &str| {
        let o = run(Command::new("dpkg-deb").arg("--field").arg(&deb).arg(name));
        text(&o).trim().to_owned()
    };
    assert_eq!(field("Package"), "hde");
    assert_eq!(field("Version"), version);
    assert_eq!(field("Architecture"), "amd64");
    let depends = field("Depends");
    for dep in ["libc6 (>=", "libgstreamer1.0-0", "libstdc++6", "systemd"] {
        assert!(depends.contains(dep), "Depends lacks {dep}: {depends}");
    }
    let control = out_dir.join("control");
    run(Command::new("dpkg-deb")
        .arg("--control")
        .arg(&deb)
        .arg(&control));
    assert_eq!(
        std::fs::read_to_string(control.join("conffiles")).unwrap(),
        "/etc/hde/hde.toml\n"
    );
    assert_enables_nothing(&control);

    // Installed by dpkg: the files it records, the conffile, the scripts'
    // work (the user hde in the group video, /tmp/iceoryx2 owned by it).
    run(dpkg(&root).arg("--install").arg(&deb));
    let query = |format: &str| {
        let o = run(Command::new("dpkg-query")
            .arg(format!("--root={}", root.display()))
            .args(["--show", &format!("--showformat={format}"), "hde"]));
        text(&o)
    };
    assert_eq!(query("${Status}"), "install ok installed");
    let conffiles = query("${Conffiles}");
    assert!(
        conffiles.trim().starts_with("/etc/hde/hde.toml "),
        "{conffiles}"
    );
    let listed = text(&run(Command::new("dpkg-query")
        .arg(format!("--root={}", root.display()))
        .args(["--listfiles", "hde"])));
    let mut files: Vec<&str> = listed
        .lines()
        .filter(|p| root.join(p.trim_start_matches('/')).is_file())
        .collect();
    files.sort();
    assert_eq!(files, FILES);
    let bin = root.join("usr/bin/hde");
    let mode = std::os::unix::fs::PermissionsExt::mode(&bin.metadata().unwrap().permissions());
    assert_eq!(mode & 0o777, 0o755);
    let sections = text(&run(Command::new("readelf").arg("--sections").arg(&bin)));
    assert!(
        !sections.contains(".symtab") && !sections.contains(".debug_line"),
        "not stripped: {sections}"
    );
    assert_eq!(
        std::fs::read(root.join("etc/hde/hde.toml")).unwrap(),
        std::fs::read(repo_root().join("deploy/hde.toml")).unwrap()
    );
    let passwd = std::fs::read_to_string(root.join("etc/passwd")).unwrap();
    let hde_user = passwd
        .lines()
        .find(|l| l.starts_with("hde:"))
        .unwrap_or_else(|| panic!("no user hde made by the postinst:\n{passwd}"));
    let uid: u32 = hde_user.split(':').nth(2).unwrap().parse().unwrap();
    let group = std::fs::read_to_string(root.join("etc/group")).unwrap();
    assert!(
        group
            .lines()
            .any(|l| l.starts_with("video:") && l.ends_with(":hde")),
        "{group}"
    );
    let iox = root.join("tmp/iceoryx2");
    let meta = iox.metadata().expect("/tmp/iceoryx2 made by the postinst");
    assert_eq!(std::os::unix::fs::MetadataExt::uid(&meta), uid);
    assert!(
        !root
            .join("etc/systemd/system/multi-user.target.wants")
            .exists(),
        "the package enabled the service"
    );

    // The installed, stripped binary runs and finds the installed library
    // and model beside itself (from /, away from the repository).
    let version_line = text(&run(Command::new(&bin).arg("--version")));
    assert_eq!(version_line.trim(), format!("hde {version}"));
    let out = run(Command::new(&bin)
        .args(["config", "check"])
        .arg(root.join("etc/hde/hde.toml")));
    assert_eq!(text(&out).trim(), "ok");
    let inst = Instance::new("deb", "");
    let out = run(Command::new(&bin)
        .args(["run", "--quiet", "--frames", "20", "--config"])
        .arg(&inst.config)
        .current_dir("/")
        .env_remove("HDE_MODEL")
        .env_remove("HDE_ORT_LIB")
        .env_remove("HDE_DETECTOR")
        .env_remove("HDE_CONFIG_TOML"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    let bindir = root.join("usr/bin").display().to_string();
    assert!(
        stderr.contains(&format!(
            "runtime={bindir}/../lib/hde/libonnxruntime.so.1.31.1"
        )) && stderr.contains(&format!(
            "model={bindir}/../share/hde/models/heading-mobilenet-a025.onnx"
        )),
        "not the packaged library and model: {stderr}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(text(&out).lines().last().unwrap()).unwrap();
    assert_eq!(summary["frames"], 20, "{summary}");
    inst.assert_clean();

    // The installed unit verifies (its ExecStart pointed at the installed
    // binary inside the scratch root, which verify checks is executable).
    let unit = std::fs::read_to_string(root.join("usr/lib/systemd/system/hde.service")).unwrap();
    assert!(
        unit.contains("ExecStart=/usr/bin/hde run --quiet --config /etc/hde/hde.toml")
            && unit.contains("Documentation=file:///usr/share/doc/hde/README.md"),
        "{unit}"
    );
    let check = out_dir.join("verify/hde.service");
    std::fs::create_dir_all(check.parent().unwrap()).unwrap();
    std::fs::write(
        &check,
        unit.replace(
            "ExecStart=/usr/bin/hde",
            &format!("ExecStart={}", bin.display()),
        ),
    )
    .unwrap();
    let out = run(Command::new("systemd-analyze").arg("verify").arg(&check));
    assert!(
        out.stderr.is_empty(),
        "systemd-analyze verify: {}",
        String::from_utf8_lossy(&out.stderr)
    );

    // Purged: every file and the conffile go, the user stays.
    run(dpkg(&root).arg("--purge").arg("hde"));
    for f in FILES {
        assert!(
            !root.join(f.trim_start_matches('/')).exists(),
            "{f} left after purge"
        );
    }
    assert!(!root.join("etc/hde").exists());
    assert!(std::fs::read_to_string(root.join("etc/passwd"))
        .unwrap()
        .contains("hde:"));
    std::fs::remove_dir_all(&root).unwrap();
    std::fs::remove_dir_all(&out_dir).unwrap();
}

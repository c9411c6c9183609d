//! Probes what the machine allows the multi-process tests to do, so that a
//! test which cannot run here is reported as ignored with the reason instead
//! of passing without having run.

use std::process::Command;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(hde_no_private_mounts)");
    println!("cargo::rerun-if-changed=build.rs");
    // A private mount namespace (the journald test's own /run).
    let private_mounts = Command::new("unshare")
        .args(["-m", "true"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !private_mounts {
        println!("cargo::warning=`unshare -m` is refused here: the journald test will be ignored");
        println!("cargo::rustc-cfg=hde_no_private_mounts");
    }
}

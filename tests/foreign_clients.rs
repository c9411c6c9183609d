//! A client cannot break the daemon: a program that created hde's pose
//! service first with iceoryx2's default queue sizes (its usual
//! `open_or_create`) makes `hde run` stop at once with one line naming the
//! service, each setting that differs and the process that holds it; once
//! that program is gone the daemon runs.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Stdio;

use hde_integration_tests::Instance;
use hde_shm_types::open::LAYOUT_ATTRIBUTE;
use hde_shm_types::{ActorPose, LAYOUT_VERSION};
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeSpecifier, AttributeValue};

#[test]
fn a_service_created_first_with_default_sizes_is_named_with_what_differs_and_who_holds_it() {
    let inst = Instance::new("foreign", "");
    let node = NodeBuilder::new()
        .config(&inst.iox_config())
        .create::<ipc::Service>()
        .unwrap();
    let name = format!("{}/actor_pose", inst.prefix);
    // A planner written from the docs: hde's type and attribute, iceoryx2's
    // default sizes, created because it started before the daemon.
    let attrs = AttributeSpecifier::new()
        .define(
            &AttributeKey::new(LAYOUT_ATTRIBUTE.as_bytes()).unwrap(),
            &AttributeValue::new(LAYOUT_VERSION.to_string().as_bytes()).unwrap(),
        )
        .unwrap();
    let foreign = node
        .service_builder(&ServiceName::new(&name).unwrap())
        .publish_subscribe::<ActorPose>()
        .create_with_attributes(&attrs)
        .unwrap();
    let out = inst
        .hde(&["run", "--quiet", "--frames", "30"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "hde run started over a foreign service: {stderr}"
    );
    let lines: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("exists with settings"))
        .collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    let line = lines[0];
    eprintln!("{line}");
    for needed in [
        format!("{name:?}"),
        "max_subscribers 8 where hde needs 16".to_owned(),
        "history_size 0 where hde needs 1".to_owned(),
        format!("pid {}", std::process::id()),
        "open, never create".to_owned(),
    ] {
        assert!(line.contains(&needed), "{needed:?} missing in: {line}");
    }
    // The foreign program gone, the daemon runs.
    drop(foreign);
    drop(node);
    let (summary, _) = inst.run_frames(30, &[]);
    hde_integration_tests::assert_accounted(&summary, 30, 27);
    inst.assert_clean();
}

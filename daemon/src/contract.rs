//! `hde contract`: the wire contract of an instance for programs in other
//! languages (`docs/consumers.md`), printed from `hde_shm_types::contract`,
//! which derives every number from the Rust types.

use hde_config::Config;
use hde_shm_types::contract::{self, ServiceContract, TypeLayout};
use hde_shm_types::{ServiceNames, LAYOUT_VERSION};
use serde_json::{json, Value};

use crate::ipc::IpcError;
use hde_shm_types::open::OpenError;

fn type_json(t: &TypeLayout) -> Value {
    let fields: Vec<Value> = t
        .fields
        .iter()
        .map(|f| json!({"name": f.name, "type": f.ty, "offset": f.offset, "size": f.size}))
        .collect();
    json!({"name": t.name, "type_name": t.type_name, "size": t.size, "align": t.align, "fields": fields})
}

fn service_json(names: &ServiceNames, s: &ServiceContract) -> Value {
    let sp = &s.spec;
    json!({
        "name": names.node(s.leaf),
        "payload": s.payload,
        "payload_is_slice": s.slice,
        "user_header": s.user_header,
        "publish_subscribe": {
            "max_publishers": sp.max_publishers,
            "max_subscribers": sp.max_subscribers,
            "history_size": sp.history,
            "subscriber_max_buffer_size": sp.buffer,
            "subscriber_max_borrowed_samples": sp.borrowed,
            "publisher_max_loaned_samples": sp.max_loaned,
            "enable_safe_overflow": true,
        },
        "event": {
            "name": names.node(s.leaf),
            "max_notifiers": sp.event_notifiers(),
            "max_listeners": sp.event_listeners(),
        },
    })
}

/// The contract of the instance `cfg` names, as one JSON object.
pub fn json(cfg: &Config) -> Result<Value, IpcError> {
    let names = ServiceNames::new(&cfg.instance.prefix).map_err(|_| OpenError::BadName {
        service: cfg.instance.prefix.clone(),
    })?;
    let (key, value) = contract::layout_attribute();
    let iox = crate::ipc::iceoryx2_config(&cfg.instance.iceoryx2_prefix)?;
    Ok(json!({
        "layout_version": LAYOUT_VERSION,
        "prefix": names.prefix(),
        "iceoryx2": {
            // The workspace pins iceoryx2 = "=0.10.0"; peers of other
            // iceoryx2 versions may not share services.
            "version": "0.10.0",
            "service_type": "ipc",
            "prefix": iox.global.prefix.to_string(),
            "root_path": iox.global.root_path().to_string(),
        },
        "attribute": {"key": key, "value": value},
        "clock": "CLOCK_MONOTONIC, nanoseconds (FrameMeta.capture_ns, done_ns)",
        "open": "open, never create: the daemon creates every service",
        "types": contract::types().iter().map(type_json).collect::<Vec<_>>(),
        "services": contract::services().iter().map(|s| service_json(&names, s)).collect::<Vec<_>>(),
    }))
}

/// The contract as text: one line per service, then each type's fields.
pub fn render(v: &Value) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "layout version {}, attribute {}={:?}, iceoryx2 {} domain {:?}; open, never create",
        v["layout_version"],
        v["attribute"]["key"],
        v["attribute"]["value"].as_str().unwrap_or(""),
        v["iceoryx2"]["version"].as_str().unwrap_or(""),
        v["iceoryx2"]["prefix"].as_str().unwrap_or(""),
    );
    for s in v["services"].as_array().into_iter().flatten() {
        let ps = &s["publish_subscribe"];
        let _ = writeln!(
            out,
            "service {:<22} payload {}{} header {}  publishers {} subscribers {} history {} buffer {} borrowed {}; event notifiers {} listeners {}",
            s["name"].as_str().unwrap_or(""),
            s["payload"].as_str().unwrap_or(""),
            if s["payload_is_slice"] == true { "[]" } else { "" },
            s["user_header"].as_str().unwrap_or(""),
            ps["max_publishers"], ps["max_subscribers"], ps["history_size"],
            ps["subscriber_max_buffer_size"], ps["subscriber_max_borrowed_samples"],
            s["event"]["max_notifiers"], s["event"]["max_listeners"],
        );
    }
    for t in v["types"].as_array().into_iter().flatten() {
        let _ = writeln!(
            out,
            "{} ({}): size {}, align {}",
            t["name"].as_str().unwrap_or(""),
            t["type_name"].as_str().unwrap_or(""),
            t["size"],
            t["align"]
        );
        for f in t["fields"].as_array().into_iter().flatten() {
            let _ = writeln!(
                out,
                "  {:>5}  {:<16} {} ({} bytes)",
                f["offset"].as_u64().unwrap_or(0),
                f["name"].as_str().unwrap_or(""),
                f["type"].as_str().unwrap_or(""),
                f["size"]
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_contract_names_the_instance_and_every_service() {
        let mut cfg = Config::default();
        cfg.instance.prefix = "cam2".into();
        let v = json(&cfg).unwrap();
        let services = v["services"].as_array().unwrap();
        assert_eq!(services.len(), 8);
        let pose = services
            .iter()
            .find(|s| s["name"] == "cam2/actor_pose")
            .unwrap();
        assert_eq!(pose["payload"], "hde::ActorPose@1");
        assert_eq!(pose["publish_subscribe"]["max_subscribers"], 16);
        assert_eq!(pose["event"]["max_listeners"], 17);
        assert_eq!(v["attribute"]["value"], "1");
        let text = render(&v);
        assert!(
            text.contains("cam2/frames")
                && text.contains("ActorPose (hde::ActorPose@1): size 224, align 8"),
            "{text}"
        );
    }
}

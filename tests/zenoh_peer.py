"""A Zenoh peer standing in for a ROS 2 node on rmw_zenoh (tests/zenoh.rs).

It connects to hde's bridge (retrying until it listens), takes every
sample under `<domain>/**` and every liveliness token under `@ros2_lv/**`,
and, once the bridge's publisher token is gone again (the run ended) or
after --timeout seconds, writes what it saw as JSON: each sample's key,
its CDR body decoded by `rosbags` (an independent decoder) and its
attachment decoded by zenoh's own deserializer; the tokens as the
liveliness subscriber and a liveliness get saw them; the RIHS01 hash
`rosbags` computes for the type; and XXH3-128 of the publisher's token
(rmw_zenoh's GID) by the `xxhash` package. It prints "ready" once its
subscribers are declared.

Installed by `make zenoh-peer` (tests/requirements-zenoh.txt) into
.deps/zenoh-venv.
"""

import argparse
import json
import struct
import sys
import threading
import time

import xxhash
import zenoh
from rosbags.typesys import Stores, get_typestore
from zenoh.ext import Int64, z_deserialize

TYPE = "geometry_msgs/msg/PoseWithCovarianceStamped"


def session(connect):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([connect]))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/retry",
                      '{"period_init_ms": 50, "period_max_ms": 100, "period_increase_factor": 1.0}')
    return zenoh.open(conf)


def bits(values):
    """The doubles' IEEE bits as integers: JSON keeps those exactly."""
    return [struct.unpack("<Q", struct.pack("<d", float(v)))[0] for v in values]


def decode(ts, key, payload, attachment):
    m = ts.deserialize_cdr(payload, TYPE)
    out = {
        "key": key,
        "encapsulation": payload[:4].hex(),
        "sec": int(m.header.stamp.sec),
        "nanosec": int(m.header.stamp.nanosec),
        "frame_id": m.header.frame_id,
        "position": bits((m.pose.pose.position.x, m.pose.pose.position.y,
                          m.pose.pose.position.z)),
        "orientation": bits((m.pose.pose.orientation.x, m.pose.pose.orientation.y,
                             m.pose.pose.orientation.z, m.pose.pose.orientation.w)),
        "covariance": bits(m.pose.covariance),
        "attachment": None,
    }
    if attachment is not None:
        seq, stamp, gid = z_deserialize(tuple[Int64, Int64, bytes], zenoh.ZBytes(attachment))
        out["attachment"] = {"sequence_number": int(seq), "source_timestamp": int(stamp),
                             "source_gid": gid.hex(), "len": len(attachment)}
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--timeout", type=float, default=120.0)
    a = ap.parse_args()

    lock = threading.Lock()
    raw = []
    events = []
    pub_gone = threading.Event()
    seen_pub = []

    def on_sample(s):
        att = s.attachment.to_bytes() if s.attachment is not None else None
        with lock:
            raw.append((str(s.key_expr), s.payload.to_bytes(), att))

    def on_token(s):
        key = str(s.key_expr)
        put = s.kind == zenoh.SampleKind.PUT
        with lock:
            events.append({"key": key, "put": put})
            if "/MP/" in key:
                if put:
                    seen_pub.append(key)
                elif seen_pub:
                    pub_gone.set()

    z = session(a.connect)
    sub = z.declare_subscriber(f"{a.domain}/**", on_sample)
    lsub = z.liveliness().declare_subscriber("@ros2_lv/**", on_token, history=True)
    print("ready", flush=True)

    got = []
    deadline = time.monotonic() + a.timeout
    while time.monotonic() < deadline and not pub_gone.is_set():
        with lock:
            first = bool(raw)
        if first and not got:
            # The tokens as a liveliness query answers them, while the bridge runs.
            got = [str(r.ok.key_expr) for r in z.liveliness().get("@ros2_lv/**", timeout=5.0)
                   if r.ok is not None]
        time.sleep(0.02)
    # Samples put just before the token went are in flight no longer than this.
    time.sleep(0.5)
    sub.undeclare()
    lsub.undeclare()
    z.close()

    ts = get_typestore(Stores.ROS2_JAZZY)
    with lock:
        samples = [decode(ts, k, p, att) for k, p, att in raw]
        pubs = list(seen_pub)
    result = {
        "samples": samples,
        "token_events": events,
        "liveliness_get": got,
        "rihs01": ts.hash_rihs01(TYPE),
        "publisher_gid_xxh3": {k: xxhash.xxh3_128_intdigest(k.encode()).to_bytes(16, "little").hex()
                               for k in pubs},
        "publisher_gone": pub_gone.is_set(),
    }
    with open(a.out, "w") as f:
        json.dump(result, f)
    print(f"done: {len(samples)} samples, {len(events)} token events", flush=True)


if __name__ == "__main__":
    sys.exit(main())

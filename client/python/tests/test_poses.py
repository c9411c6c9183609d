"""hde_client against a running pipeline: every pose of `hde run --frames 600`
arrives in order, in this process and in the example planner; the bytes of a
pose are where `hde contract --json` says; health follows the daemon; nothing
of the instance is left in /dev/shm or /tmp/iceoryx2."""

import gc
import itertools
import json
import math
import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

import hde_client

ROOT = Path(__file__).resolve().parents[3]
HDE = Path(os.environ.get("HDE_BIN", ROOT / "target" / "release" / "hde"))
FRAMES = 600
_counter = itertools.count()

# Rust scalar types of the contract -> struct format characters.
SCALAR = {"u64": "Q", "i64": "q", "u32": "I", "i32": "i", "f64": "d", "f32": "f"}


class Instance:
    """A private hde instance: its own service prefix and iceoryx2 domain."""

    def __init__(self, tmp_path, tag):
        n = next(_counter)
        self.prefix = f"py{os.getpid()}_{n}_{tag}"
        self.iox = f"hdepy{os.getpid()}x{n}_"
        self.wrong = f"hdepy{os.getpid()}w{n}_"
        self.config = tmp_path / "hde.toml"
        self.config.write_text(f'[instance]\nprefix = "{self.prefix}"\niceoryx2_prefix = "{self.iox}"\n')

    def hde(self, *args, **kw):
        return subprocess.Popen([str(HDE), *args, "--config", str(self.config)], cwd=ROOT, **kw)

    def leftovers(self):
        found = []
        for d in ["/dev/shm", "/tmp/iceoryx2", "/tmp/iceoryx2/nodes", "/tmp/iceoryx2/services"]:
            try:
                names = os.listdir(d)
            except FileNotFoundError:
                continue
            found += [f"{d}/{f}" for f in names
                      if (self.iox in f or self.wrong in f) and not f.endswith(".global_mgmt")]
        return found

    def remove_node_counter(self):
        for f in os.listdir("/dev/shm"):
            if f.startswith((self.iox, self.wrong)) and f.endswith(".global_mgmt"):
                os.remove(f"/dev/shm/{f}")


@pytest.fixture
def instance(tmp_path, request):
    assert HDE.is_file(), f"{HDE} is missing: run `make build` first"
    inst = Instance(tmp_path, request.node.name[5:13])
    yield inst
    inst.remove_node_counter()


def contract(inst):
    out = subprocess.run([str(HDE), "contract", "--json", "--config", str(inst.config)],
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def field_values(raw, layout):
    """Every scalar or scalar-array field of `layout`, read from `raw` at the contract's offsets."""
    values = {}
    for f in layout["fields"]:
        ty = f["type"]
        if ty in SCALAR:
            values[f["name"]] = struct.unpack_from("<" + SCALAR[ty], raw, f["offset"])[0]
        elif ty.startswith("[") and ty[1:].split(";")[0] in SCALAR:
            elem, count = ty[1:-1].split("; ")
            values[f["name"]] = struct.unpack_from(f"<{count}{SCALAR[elem]}", raw, f["offset"])
    return values


def test_every_pose_arrives_in_order_here_and_in_the_example_planner(instance):
    poses = hde_client.PoseSubscriber(prefix=instance.prefix, iceoryx2_prefix=instance.iox)
    assert poses.health().state == "pipeline_down"
    assert poses.wait(0.05) is None
    planner = subprocess.Popen(
        [sys.executable, str(ROOT / "client" / "python" / "examples" / "planner.py"), instance.prefix, instance.iox],
        stdout=subprocess.PIPE, text=True)
    assert planner.stdout.readline().strip() == "waiting for poses"
    run = instance.hde("run", "--quiet", "--frames", str(FRAMES), stdout=subprocess.PIPE, text=True)
    got, fresh, wrong_domain = [], 0, None
    while True:
        p = poses.wait_each(2.0)
        if p is None:
            if run.poll() is not None:
                break
            continue
        got.append(p)
        fresh += poses.health().state == "fresh"
        if wrong_domain is None:
            # A planner with another iceoryx2 prefix is told at once where the daemon is.
            with pytest.raises(hde_client.ClientError) as e:
                hde_client.PoseSubscriber(prefix=instance.prefix, iceoryx2_prefix=instance.wrong)
            wrong_domain = str(e.value)
    summary = json.loads(run.stdout.read().strip().splitlines()[-1])
    assert run.wait() == 0
    lines = planner.communicate(timeout=30)[0].splitlines()
    assert planner.returncode == 0

    # Every pose the pipeline made (a loaded machine may make it drop a
    # frame, counted in its summary), in order, valid, here and in the planner.
    made = summary["poses"]
    assert summary["frames"] == FRAMES and made >= FRAMES * 0.9, summary

    def in_order(seqs):
        return len(seqs) == made and all(a < b < FRAMES for a, b in zip(seqs, seqs[1:]))

    assert in_order([p.seq for p in got]), summary
    assert all(p.valid and "VALID" in p.flags for p in got)
    assert in_order([int(line.split()[0]) for line in lines]), summary
    assert all(" x " in line for line in lines)
    # gaps: the seqs skipped between two received poses.
    assert poses.received == made and poses.gaps == got[-1].seq - got[0].seq + 1 - made
    # Health said fresh while the poses came, and down once the daemon stopped.
    assert fresh > 0
    assert poses.health().state == "pipeline_down"
    assert f'"{instance.iox}"' in wrong_domain and f'"{instance.wrong}"' in wrong_domain, wrong_domain
    assert "\n" not in wrong_domain and "iceoryx2_prefix" in wrong_domain

    # The pose's numbers are the bytes at the contract's offsets.
    c = contract(instance)
    layout = next(t for t in c["types"] if t["name"] == "ActorPose")
    meta = next(t for t in c["types"] if t["name"] == "FrameMeta")
    assert layout["type_name"] == "hde::ActorPose@1" and hde_client.LAYOUT_VERSION == c["layout_version"]
    assert sum(f["size"] for f in layout["fields"]) == layout["size"], "no padding: to_bytes is the sample"
    meta_off = layout["fields"][0]["offset"]
    for p in got[:50] + got[-50:]:
        raw = p.to_bytes()
        assert len(raw) == layout["size"]
        v = field_values(raw, layout)
        m = field_values(raw[meta_off:], meta)
        assert (m["seq"], m["capture_ns"], m["done_ns"]) == (p.seq, p.capture_ns, tuple(p.done_ns))
        assert (v["x"], v["y"], v["theta_world"], v["range_m"]) == (p.x, p.y, p.theta_world, p.range_m)
        assert v["covariance"] == tuple(itertools.chain(*p.covariance))
        assert v["velocity"] == p.velocity
        assert (v["status"], v["track_id"], v["class"]) == (p.status, p.track_id, p.class_id)
        assert math.isclose(v["theta_image"], p.theta_image, rel_tol=1e-6)
        assert p.latency_s is not None and 0 < p.latency_s < p.age_s

    # Nothing of the instance is left once the subscriber is gone.
    del poses, got
    gc.collect()
    assert instance.leftovers() == []


def test_bad_arguments_are_errors_naming_the_problem(instance):
    with pytest.raises(hde_client.ClientError, match="may only contain"):
        hde_client.PoseSubscriber(prefix="a/b", iceoryx2_prefix=instance.iox)
    with pytest.raises(ValueError, match="timeout_s"):
        hde_client.PoseSubscriber(prefix=instance.prefix, iceoryx2_prefix=instance.iox).wait(-1.0)
    gc.collect()
    assert instance.leftovers() == []

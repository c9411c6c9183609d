"""A synthetic run and a vtest.avi run (its frames 0-39: 350-794 are
reserved) recorded by `hde run --record` and read back by an independent
reader: PyPI's `mcap` (1.6.0) with `mcap-protobuf-support`
(tests/requirements-mcap.txt, `make mcap-venv`): the schemas, the channel
counts in the file's statistics, one decoded message of every channel.
Run by `make test` from the repository root after `make build`."""

import glob
import json
import os
import subprocess
import tempfile

import pytest

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

HDE = os.path.join(os.getcwd(), "target", "release", "hde")

PROTOBUF = {
    "/hde/image": "foxglove.CompressedImage",
    "/hde/camera_calibration": "foxglove.CameraCalibration",
    "/hde/annotations/boxes": "foxglove.ImageAnnotations",
    "/hde/annotations/heading": "foxglove.ImageAnnotations",
    "/tf": "foxglove.FrameTransform",
    "/hde/actor/pose": "foxglove.PoseInFrame",
    "/hde/actor/path": "foxglove.SceneUpdate",
}
JSON = {
    "/hde/actor/pose_json": "hde.ActorPose",
    "/hde/detections": "hde.Detections",
    "/hde/camera_pose": "hde.CameraPose",
    "/hde/stats": "hde.StageStats",
}


def record(tmp, frames, base=None):
    """Records `frames` frames of the synthetic scene, or of the config
    file `base` (a real camera's), under a prefix of this process's own."""
    pid = os.getpid()
    cfg = os.path.join(tmp, "hde.toml")
    with open(cfg, "w") as f:
        if base:
            with open(base) as b:
                f.write(b.read() + "\n")
        f.write(f'[instance]\nprefix = "py{pid}_mcap"\niceoryx2_prefix = "hdepy{pid}m_"\n')
    out = os.path.join(tmp, "run.mcap")
    p = subprocess.run(
        [HDE, "run", "--quiet", "--frames", str(frames), "--record", out, "--config", cfg],
        capture_output=True,
        text=True,
        timeout=120,
    )
    # iceoryx2's node counter of the prefix outlives the run.
    for f in glob.glob(f"/dev/shm/hdepy{pid}m_*.global_mgmt"):
        os.remove(f)
    assert p.returncode == 0, p.stderr
    return out, json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize(
    "base, frames, rate",
    [(None, 60, 30), ("deploy/vtest.toml", 40, 10)],
    ids=["synthetic", "vtest"],
)
def test_pypi_mcap_reads_every_channel_of_a_recording(base, frames, rate):
    with tempfile.TemporaryDirectory() as tmp:
        path, summary = record(tmp, frames, base)
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            s = reader.get_summary()
            topics = {c.topic: c for c in s.channels.values()}
            counts = {c.topic: s.statistics.channel_message_counts.get(i, 0) for i, c in s.channels.items()}
            for topic, schema in {**PROTOBUF, **JSON}.items():
                assert topic in topics, topic
                assert s.schemas[topics[topic].schema_id].name == schema, topic
            assert counts["/hde/actor/pose_json"] <= frames
            assert counts["/hde/actor/pose_json"] >= 0.9 * summary["poses"], (counts, summary)
            assert summary["poses"] >= 0.8 * frames, summary
            assert counts["/tf"] == 2 * counts["/hde/camera_pose"]
            # 10 images a second at most (a loaded machine's recorder may
            # drop some, counted in its log).
            assert 1 <= counts["/hde/image"] <= frames * 10 / rate + 2, counts
            assert counts["/hde/camera_calibration"] == counts["/hde/image"]
            decoded = {}
            for _schema, channel, message, proto in reader.iter_decoded_messages(topics=list(PROTOBUF)):
                decoded.setdefault(channel.topic, (message, proto))
        with open(path, "rb") as f:
            for _schema, channel, message in make_reader(f).iter_messages(topics=list(JSON)):
                decoded.setdefault(channel.topic, (message, json.loads(message.data)))
        assert set(decoded) == set(PROTOBUF) | set(JSON)
        image = decoded["/hde/image"][1]
        assert image.format == "jpeg" and image.data[:2] == b"\xff\xd8"
        cal = decoded["/hde/camera_calibration"][1]
        assert len(cal.K) == 9 and cal.K[0] > 0 and cal.frame_id == "camera"
        assert decoded["/tf"][1].parent_frame_id == "world"
        pose = decoded["/hde/actor/pose"][1]
        assert pose.frame_id == "world"
        assert len(decoded["/hde/actor/path"][1].entities[0].lines[0].points) >= 1
        assert len(decoded["/hde/annotations/heading"][1].points) == 2
        pj = decoded["/hde/actor/pose_json"][1]
        assert len(pj["covariance"]) == 9 and len(pj["velocity"]) == 2
        # Log times are the frames' capture_ns.
        assert decoded["/hde/actor/pose_json"][0].log_time == pj["capture_ns"]
        assert decoded["/hde/stats"][1]["stage"] in ("capture", "crop", "infer", "raycast", "detect")

#!/usr/bin/env python3
"""Cross-view check of the Pose2Sim recordings' labels: the four cameras film
the same instants, so one person's facing in the world, read back from each
camera's label, must agree.

Usage:
  python3 tools/pose2sim_views.py runs/footage/p2s-multi [--calib .deps/media/pose2sim-calib.qca.txt]

PREFIX names the recordings PREFIX-cam01 .. PREFIX-cam04 (`hde run
--record-tracks`, labelled by `hde-train label`). For each labelled crop:
the foot point (the box's bottom centre) is cast onto the floor (z = 0)
through its camera (tools/pose2sim_cameras.py's reading of the calibration;
distortion ignored, under 1 % of the radius here), and the world heading psi
is the ground direction whose image at that point has the label's angle
theta_image (0 = image right, +90 = image up). Crops of the same frame in two
cameras whose floor points are within --radius metres are taken as the same
person. Printed: how far apart those floor points are (a check of the
calibration and of the frames being in step) and how far apart the two
cameras' world headings are (a check of the labels: a teacher error in one
view shows as a disagreement).
"""
import argparse
import csv
import itertools
import math
import os
import statistics
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from pose2sim_cameras import read_qca  # noqa: E402


def floor_point(c, u, v):
    x, y = (u - c["cx"]) / c["fx"], (v - c["cy"]) / c["fy"]
    d = [x * r + y * w + f for r, w, f in zip(c["right"], c["down"], c["fwd"])]
    if d[2] >= 0:
        return None
    t = -c["centre"][2] / d[2]
    return [a + t * b for a, b in zip(c["centre"], d)]


def world_heading(c, u, v, g, theta):
    """The psi (degrees) of the ground direction at g = floor_point(c, u, v)
    whose image at (u, v) has the angle theta. The floor's image is a
    homography of it, so the image line through (u, v) at theta is the
    image of one floor line: the one through g and the floor point of any
    other pixel on it."""
    t = math.radians(theta)
    h = floor_point(c, u + 10.0 * math.cos(t), v - 10.0 * math.sin(t))
    if h is None:
        return None
    return math.degrees(math.atan2(h[1] - g[1], h[0] - g[0])) % 360.0


def load(prefix, cams):
    out = {}
    for c in cams:
        d = f"{prefix}-{c['name']}"
        labels = {r["file"]: r for r in csv.DictReader(open(os.path.join(d, "index.csv"))) if r["theta_image"]}
        for r in csv.DictReader(open(os.path.join(d, "tracks.csv"))):
            if r["file"] not in labels:
                continue
            u, v = 0.5 * (float(r["box_x0"]) + float(r["box_x1"])), float(r["box_y1"])
            g = floor_point(c, u, v)
            theta = math.degrees(float(labels[r["file"]]["theta_image"]))
            psi = None if g is None else world_heading(c, u, v, g, theta)
            if psi is None:
                continue
            out.setdefault(int(r["frame"]), []).append((c["name"], r["file"], g, psi))
    return out


def pct(xs, lim):
    return 100.0 * sum(x <= lim for x in xs) / len(xs)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("prefix")
    ap.add_argument("--calib", default=".deps/media/pose2sim-calib.qca.txt")
    ap.add_argument("--radius", type=float, default=0.5)
    ap.add_argument(
        "--outliers",
        action="store_true",
        help="list the crops seen by three cameras or more that disagree by > 45 deg with every other view of their person",
    )
    a = ap.parse_args()
    cams = read_qca(a.calib)
    frames = load(a.prefix, cams)
    dists, diffs = [], []
    votes = {}
    for frame, crops in sorted(frames.items()):
        for p, q in itertools.combinations(crops, 2):
            if p[0] == q[0]:
                continue
            dist = math.dist(p[2][:2], q[2][:2])
            if dist > a.radius:
                continue
            dists.append(dist)
            diffs.append(abs((p[3] - q[3] + 180) % 360 - 180))
            for x in (p, q):
                votes.setdefault((x[0], x[1]), []).append(diffs[-1])
    if not diffs:
        print("no crop seen by two cameras")
        return 1
    print(f"{a.prefix}: {sum(len(v) for v in frames.values())} labelled crops, {len(diffs)} cross-view pairs")
    print(f"  floor points of a pair: median {statistics.median(dists):.2f} m apart")
    print(
        f"  world headings of a pair: median {statistics.median(diffs):.1f} deg apart, "
        f"within 22.5 deg {pct(diffs, 22.5):.1f} %, within 45 deg {pct(diffs, 45):.1f} %, "
        f"> 135 deg (front/back) {100 - pct(diffs, 135):.1f} %"
    )
    if a.outliers:
        for (cam, f), ds in sorted(votes.items()):
            if len(ds) >= 2 and min(ds) > 45:
                print(f"  outlier {a.prefix}-{cam}/{f}: " + ", ".join(f"{d:.0f}" for d in ds))
    return 0


if __name__ == "__main__":
    sys.exit(main())

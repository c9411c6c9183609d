#!/usr/bin/env python3
"""The Pose2Sim demo cameras (Qualisys `Calib.qca.txt`) as hde `[camera]`
sections, with the checks that the conversion is right.

Usage:
  python3 tools/pose2sim_cameras.py .deps/media/pose2sim-calib.qca.txt
  .deps/venv-detector/bin/python tools/pose2sim_cameras.py CALIB \\
      --draw cam01 FRAME.png OUT.png      # needs Pillow

What the file holds, per camera (read with the checks below, not assumed):
* intrinsic: focalLengthU/V and centerPointU/V in 1/64 sensor pixels (the
  sensor is sensorMaxU/64 x sensorMaxV/64 = 1087 x 1919, fov_video 0..1087 x
  0..1919; the videos are 1080 x 1920, the same pixels without the last
  columns, so no offset or scale); radialDistortion1/2 and
  tangentalDistortion1/2 are OpenCV's k1, k2, p1, p2 (hde's distortion is
  [k1, k2, p1, p2, k3], k3 = radialDistortion3 = 0).
* transform: the camera centre x, y, z in mm in the lab's world frame (z up,
  the origin on the floor in the middle of the capture area) and a rotation
  r11..r33 whose ROWS are the camera's Qualisys axes in world coordinates
  (X_cam = R (X_world - C)); Qualisys' camera looks along its -z with +y up
  in the image, so OpenCV's camera axes (x right, y down, z forward) are
  row 1, -row 2 and -row 3. The check: with that reading every camera's
  optical axis points down and passes within a metre of the world origin,
  and the origin projects into the frame where the mat's centre is; read as
  columns, the horizontal viewing directions miss the origin by 52-129
  degrees (3-14 as rows).

hde's convention (config/src/camera.rs, Camera::static_pose): forward =
(cos p cos y, cos p sin y, -sin p); right0 = (sin y, -cos y, 0); down0 =
forward x right0; right = cos r right0 + sin r down0. So yaw = atan2(f_y,
f_x), pitch = asin(-f_z), roll = atan2(right . down0, right . right0). The
script rebuilds the rotation from the rounded angles and prints the largest
difference from the calibrated one, and the pixel shift that makes.
"""
import argparse
import math
import sys
import xml.etree.ElementTree as ET


def sub(a, b):
    return [x - y for x, y in zip(a, b)]


def dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def read_qca(path):
    cams = []
    for cam in ET.parse(path).getroot().findall("cameras/camera"):
        t = cam.find("transform").attrib
        i = cam.find("intrinsic").attrib
        rows = [[float(t[f"r{r}{c}"]) for c in (1, 2, 3)] for r in (1, 2, 3)]
        cams.append(
            {
                "name": cam.attrib["serial"],
                "centre": [float(t[k]) / 1000.0 for k in ("x", "y", "z")],
                # OpenCV camera axes in world coordinates
                "right": rows[0],
                "down": [-v for v in rows[1]],
                "fwd": [-v for v in rows[2]],
                "fx": float(i["focalLengthU"]) / 64.0,
                "fy": float(i["focalLengthV"]) / 64.0,
                "cx": float(i["centerPointU"]) / 64.0,
                "cy": float(i["centerPointV"]) / 64.0,
                "dist": [
                    float(i["radialDistortion1"]),
                    float(i["radialDistortion2"]),
                    float(i["tangentalDistortion1"]),
                    float(i["tangentalDistortion2"]),
                    float(i["radialDistortion3"]),
                ],
            }
        )
    return cams


def hde_angles(c):
    f, right = c["fwd"], c["right"]
    yaw = math.atan2(f[1], f[0])
    pitch = math.asin(-f[2])
    right0 = [math.sin(yaw), -math.cos(yaw), 0.0]
    down0 = cross(f, right0)
    roll = math.atan2(dot(right, down0), dot(right, right0))
    return [math.degrees(a) for a in (yaw, pitch, roll)]


def hde_axes(yaw_deg, pitch_deg, roll_deg):
    """Camera axes (right, down, forward) exactly as Camera::static_pose."""
    y, p, r = (math.radians(a) for a in (yaw_deg, pitch_deg, roll_deg))
    f = [math.cos(p) * math.cos(y), math.cos(p) * math.sin(y), -math.sin(p)]
    right0 = [math.sin(y), -math.cos(y), 0.0]
    down0 = cross(f, right0)
    right = [math.cos(r) * a + math.sin(r) * b for a, b in zip(right0, down0)]
    down = [-math.sin(r) * a + math.cos(r) * b for a, b in zip(right0, down0)]
    return right, down, f


def project(c, axes, p):
    """World point -> pixel with OpenCV's k1, k2, p1, p2, k3 model."""
    right, down, fwd = axes
    d = sub(p, c["centre"])
    xc, yc, zc = dot(d, right), dot(d, down), dot(d, fwd)
    if zc <= 0:
        return None
    x, y = xc / zc, yc / zc
    k1, k2, p1, p2, k3 = c["dist"]
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2**3
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return c["fx"] * xd + c["cx"], c["fy"] * yd + c["cy"]


def miss_distance(c):
    """How far the optical axis passes from the world origin, metres, and
    where it meets the floor."""
    o, f = c["centre"], c["fwd"]
    t = -dot(o, f)
    closest = [a + t * b for a, b in zip(o, f)]
    s = -o[2] / f[2]
    return math.sqrt(dot(closest, closest)), [a + s * b for a, b in zip(o, f)]


def report(cams):
    for c in cams:
        yaw, pitch, roll = (round(a, 2) for a in hde_angles(c))
        axes = hde_axes(yaw, pitch, roll)
        calib = (c["right"], c["down"], c["fwd"])
        err = max(abs(a - b) for u, v in zip(axes, calib) for a, b in zip(u, v))
        orth = max(
            abs(dot(u, v) - (1.0 if i == j else 0.0))
            for i, u in enumerate(calib)
            for j, v in enumerate(calib)
        )
        det = dot(cross(calib[0], calib[1]), calib[2])
        miss, floor = miss_distance(c)
        o_cal = project(c, calib, [0.0, 0.0, 0.0])
        o_hde = project(c, axes, [0.0, 0.0, 0.0])
        shift = math.dist(o_cal, o_hde)
        pos = ", ".join(f"{v:.3f}" for v in c["centre"])
        dist = ", ".join(f"{v:g}" for v in c["dist"])
        print(f"[{c['name']}]")
        print(f"  fx = {c['fx']:.2f}  fy = {c['fy']:.2f}  cx = {c['cx']:.2f}  cy = {c['cy']:.2f}")
        print(f"  distortion = [{dist}]")
        print(f"  position = [{pos}]")
        print(f"  yaw_deg = {yaw}  pitch_deg = {pitch}  roll_deg = {roll}")
        print(
            f"  check: R orthonormal to {orth:.1e}, det {det:+.6f}; the rounded angles' "
            f"rotation differs by {err:.1e} (origin moves {shift:.2f} px)"
        )
        print(
            f"  check: optical axis passes {miss:.2f} m from the world origin, meets the "
            f"floor at ({floor[0]:+.2f}, {floor[1]:+.2f}); origin at pixel "
            f"({o_cal[0]:.0f}, {o_cal[1]:.0f})"
        )


def draw(cams, name, frame, out):
    from PIL import Image, ImageDraw

    c = next(c for c in cams if c["name"] == name)
    axes = (c["right"], c["down"], c["fwd"])
    im = Image.open(frame).convert("RGB")
    d = ImageDraw.Draw(im)
    # a 0.5 m floor grid over +-2 m, the origin and the world axes (x red,
    # y green, z blue, 1 m)
    for k in range(-4, 5):
        for a, b in (([k / 2, -2, 0], [k / 2, 2, 0]), ([-2, k / 2, 0], [2, k / 2, 0])):
            pts = [project(c, axes, [a[i] + (b[i] - a[i]) * s / 20 for i in range(3)]) for s in range(21)]
            pts = [p for p in pts if p is not None]
            d.line(pts, fill=(255, 255, 0), width=2)
    o = project(c, axes, [0, 0, 0])
    for e, col in (([1, 0, 0], (255, 0, 0)), ([0, 1, 0], (0, 255, 0)), ([0, 0, 1], (0, 0, 255))):
        d.line([o, project(c, axes, e)], fill=col, width=6)
    im.save(out)
    print(f"{out}: {name}'s floor grid (0.5 m) and world axes drawn on {frame}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("calib")
    ap.add_argument("--draw", nargs=3, metavar=("CAMERA", "FRAME", "OUT"))
    a = ap.parse_args()
    cams = read_qca(a.calib)
    report(cams)
    if a.draw:
        draw(cams, *a.draw)
    return 0


if __name__ == "__main__":
    sys.exit(main())

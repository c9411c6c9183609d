#!/usr/bin/env python3
"""Pose teacher: MediaPipe BlazePose (full) on person crops -> heading, JSON lines.

Runs pose_landmark_full.tflite (tools/fetch-pose-teacher.sh puts it and a venv
with the pinned interpreter in .deps/teacher) on one crop per input line and
prints one JSON line per input line, in the same order, flushed at once, so a
caller can drive it as a subprocess (write a line, read a line) or give it a
whole manifest file.

Usage:
  .deps/teacher/venv/bin/python tools/pose_teacher.py \\
      --model .deps/teacher/pose_landmark_full.tflite [MANIFEST.jsonl | -]
  ... --info          prints the model's tensors as one JSON object and exits

Input lines (JSON objects; blank lines and lines starting with # are skipped):
  {"id": ..., "image": "frame.png", "box": [x0, y0, x1, y1]}
      a frame and a person box in its pixels (x right, y down, x1 > x0,
      y1 > y0). The script cuts the teacher's context square itself: side
      --scale (1.25) x the box HEIGHT, centred on the box centre, with the
      frame's context around the person (no grey padding). Where the square
      leaves the frame it is filled by --pad: "edge" (default: the nearest
      frame pixel, so the network sees no artificial black border) or
      "black" (zeros).
  {"id": ..., "crop": "crop.png"}
      an already cut context square (square within 1 px, any size).
  "id" is any JSON string or number and is echoed back. Relative paths are
  relative to the manifest's folder (the current folder for stdin).
  Images are read with Pillow and converted to RGB (greyscale film too).
  The last image read is kept and used again while its path, inode, size and
  mtime stay the same (give each frame its own file name when you rewrite
  frames quickly).

Model (checked at start; fetch-pose-teacher.sh checks it too), ai-edge-litert
Interpreter, num_threads=1 (--threads), batch 1:
  input_1     [1,256,256,3] float32  RGB / 255 (0..1), the square resized to
                                     256x256 (Pillow bilinear, which filters
                                     like an area average when shrinking)
  Identity    [1,195]   float32  39 landmarks x (x, y, z, visibility, presence)
                                 in input pixels; visibility and presence are
                                 logits (need a sigmoid)
  Identity_1  [1,1]     float32  pose presence, already a probability (0..1)
  Identity_2  [1,256,256,1]      segmentation logits (unused)
  Identity_3  [1,64,64,39]       heatmaps (unused)
  Identity_4  [1,117]   float32  39 world landmarks x (x, y, z), metres, origin
                                 between the hips
  Landmarks follow the BlazePose topology: 0 nose, 11/12 left/right shoulder,
  23/24 left/right hip, 33..38 auxiliary; "left" is the PERSON's left.

Axes of the world landmarks (and of every vector printed here): camera-
aligned, as MediaPipe documents them: x towards the image's right, y towards
the image's bottom (down), z away from the camera (depth); right-handed.
Checked on real footage (docs/footage.md): a person walking to the image's
right gets forward x > 0, one facing the camera forward z < 0, and shoulders
have smaller y than hips.

Heading:
  across  = (right shoulder - left shoulder) + (right hip - left hip), metres
  forward = up x across with up = (0, -1, 0), normalised: the person faces
            the horizontal direction perpendicular to their shoulder/hip line,
            front/back decided by which side the model calls left. forward_y
            is 0 by construction (a level camera: the crop's "up" is the
            world's up). A caller that knows the camera's pitch should use
            `across` with its own up vector instead.
  theta_crop_deg = atan2(forward_z, forward_x) in degrees, (-180, 180]: the
            heading in the level camera's ground plane, counted like the
            project's theta_image: 0 = towards the image's right, +90 = straight
            away from the camera (which any camera above the ground shows as
            image up), 180 = image left, -90 = towards the camera (image down).
            It is NOT yet theta_image: for a camera looking down at depression
            angle phi the ground vector is foreshortened on screen, roughly
            theta_image = atan2(sin(phi) * forward_z, forward_x); the exact
            projection at the foot point needs the camera model (the Rust
            side's job).
  Mirror check: the 256x256 input flipped left-right is run again; its
  forward vector with x negated back is mirror_forward. mirror_diff_deg is
  the angle between the two headings; mirror_agrees = mirror_diff_deg <=
  --agree-deg (default 45). A systematic front/back flip (dark coats) shows
  as a disagreement of about 180 deg.

Output line per input line:
  {"id": ..., "forward": [x, y, z], "theta_crop_deg": t,
   "across": [x, y, z], "presence": p,
   "visibility": {"left_shoulder": v, "right_shoulder": v, "left_hip": v,
                  "right_hip": v},                  (sigmoid of the logits)
   "mirror_forward": [x, y, z], "mirror_theta_crop_deg": t,
   "mirror_presence": p, "mirror_diff_deg": d, "mirror_agrees": bool,
   "world": [[x, y, z], ...],        (17 body landmarks of the unmirrored run,
                                      metres, the axes above, in the order
                                      nose, then left/right eye, ear,
                                      shoulder, elbow, wrist, hip, knee,
                                      ankle: BlazePose 0, 2, 5, 7, 8, 11-16,
                                      23-28)
   "square": [x0, y0, x1, y1],       (the context square in frame pixels; for
                                      "crop" inputs [0, 0, w, h] of the crop)
   "ms": t}                          (both interpreter runs, milliseconds)
  With --no-mirror the mirror_* fields are null. When a line cannot be used
  the script stops with exit status 2 and a message naming the line number
  and id (ManifestError); with --keep-going it prints
  {"id": ..., "line": n, "error": "..."} instead and goes on, and exits 2 at
  the end if any line failed. Exit 1: the model or the interpreter is wrong.

Needs numpy, Pillow and ai-edge-litert (pinned in fetch-pose-teacher.sh).
"""
import argparse
import json
import math
import os
import re
import sys
import time

import numpy as np

INPUT_SIZE = 256
NUM_LANDMARKS = 39
LEFT_SHOULDER, RIGHT_SHOULDER, LEFT_HIP, RIGHT_HIP = 11, 12, 23, 24
KEY_POINTS = {"left_shoulder": LEFT_SHOULDER, "right_shoulder": RIGHT_SHOULDER,
              "left_hip": LEFT_HIP, "right_hip": RIGHT_HIP}
UP = np.array([0.0, -1.0, 0.0])          # y is down in the model's axes
# The body landmarks written as "world" (BlazePose indices): nose, left and
# right eye, ear, shoulder, elbow, wrist, hip, knee, ankle; the trainer's
# auxiliary target (train/src/landmarks.rs keeps the same list).
BODY_POINTS = [0, 2, 5, 7, 8, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28]
EXPECTED = {
    "input_1": [1, INPUT_SIZE, INPUT_SIZE, 3],
    "Identity": [1, NUM_LANDMARKS * 5],
    "Identity_1": [1, 1],
    "Identity_2": [1, INPUT_SIZE, INPUT_SIZE, 1],
    "Identity_3": [1, 64, 64, NUM_LANDMARKS],
    "Identity_4": [1, NUM_LANDMARKS * 3],
}


class ManifestError(ValueError):
    """A manifest line that cannot be used; names the line and the id."""

    def __init__(self, line_no, ident, message):
        self.line_no, self.ident, self.message = line_no, ident, message
        where = f"line {line_no}" + ("" if ident is None else f" (id {json.dumps(ident)})")
        super().__init__(f"{where}: {message}")


class ModelError(RuntimeError):
    """The model file or the interpreter is not what this script expects."""


def vec(v):
    """A vector for JSON: 6 decimals, no negative zero."""
    return [round(float(x), 6) + 0.0 for x in v]


def sigmoid(x):
    return 1.0 / (1.0 + math.exp(-float(x)))


# --- the model -----------------------------------------------------------------

class Teacher:
    def __init__(self, model_path, threads=1):
        try:
            from ai_edge_litert.interpreter import Interpreter
        except ImportError as e:
            raise ModelError(f"ai_edge_litert not importable ({e}); run with "
                             ".deps/teacher/venv/bin/python (tools/fetch-pose-teacher.sh)")
        if not os.path.isfile(model_path):
            raise ModelError(f"no model at {model_path} (tools/fetch-pose-teacher.sh)")
        try:
            self.it = Interpreter(model_path=model_path, num_threads=threads)
            self.it.allocate_tensors()
        except (ValueError, RuntimeError) as e:
            raise ModelError(f"{model_path}: the interpreter cannot load it ({e})")
        self.tensors = {}
        for d in self.it.get_input_details() + self.it.get_output_details():
            self.tensors[d["name"]] = d
        got = {k: [int(v) for v in d["shape"]] for k, d in self.tensors.items()}
        if got != EXPECTED:
            raise ModelError(f"{model_path}: tensors {got}, expected {EXPECTED} "
                             "(pose_landmark_full.tflite of @mediapipe/pose)")
        for k, d in self.tensors.items():
            if d["dtype"] != np.float32:
                raise ModelError(f"{model_path}: {k} is {d['dtype']}, expected float32")

    def info(self):
        return {k: {"shape": [int(v) for v in d["shape"]], "dtype": np.dtype(d["dtype"]).name,
                    "index": int(d["index"])} for k, d in sorted(self.tensors.items())}

    def run(self, x):
        """x: 256x256x3 float32 in 0..1 -> (world 39x3, landmarks 39x5, presence)."""
        self.it.set_tensor(self.tensors["input_1"]["index"], x[None])
        self.it.invoke()
        world = self.it.get_tensor(self.tensors["Identity_4"]["index"]).reshape(NUM_LANDMARKS, 3)
        lm = self.it.get_tensor(self.tensors["Identity"]["index"]).reshape(NUM_LANDMARKS, 5)
        presence = float(self.it.get_tensor(self.tensors["Identity_1"]["index"]).reshape(-1)[0])
        return world.astype(np.float64), lm.astype(np.float64), presence


# --- geometry ------------------------------------------------------------------

def across_vector(world):
    return (world[RIGHT_SHOULDER] - world[LEFT_SHOULDER]) + (world[RIGHT_HIP] - world[LEFT_HIP])


def forward_from_across(across):
    f = np.cross(UP, across)                # = (-a_z, 0, a_x)
    n = float(np.linalg.norm(f))
    return f / n if n > 0 else f


def theta_crop_deg(forward):
    t = math.degrees(math.atan2(forward[2], forward[0]))
    return 180.0 if t == -180.0 else t


def angle_between_deg(a_deg, b_deg):
    d = (a_deg - b_deg) % 360.0
    return min(d, 360.0 - d)


# --- crops ---------------------------------------------------------------------

def context_square(box, scale):
    """[x0, y0, x1, y1] -> integer square (left, top, side) in frame pixels."""
    x0, y0, x1, y1 = box
    side = max(1, int(round(scale * (y1 - y0))))
    cx, cy = (x0 + x1) / 2.0, (y0 + y1) / 2.0
    return int(math.floor(cx - side / 2.0 + 0.5)), int(math.floor(cy - side / 2.0 + 0.5)), side


def cut_square(rgb, left, top, side, pad):
    """The side x side square at (left, top) of an HxWx3 frame, padded outside."""
    h, w = rgb.shape[:2]
    ys = np.arange(top, top + side)
    xs = np.arange(left, left + side)
    out = rgb[np.clip(ys, 0, h - 1)][:, np.clip(xs, 0, w - 1)]
    if pad == "black":
        out = out.copy()
        out[(ys < 0) | (ys >= h)] = 0
        out[:, (xs < 0) | (xs >= w)] = 0
    return out


def to_input(square_rgb):
    from PIL import Image
    im = Image.fromarray(np.ascontiguousarray(square_rgb))
    if im.size != (INPUT_SIZE, INPUT_SIZE):
        im = im.resize((INPUT_SIZE, INPUT_SIZE), Image.BILINEAR)
    return np.asarray(im, dtype=np.float32) / 255.0


class ImageCache:
    """Keeps the last image read (manifests usually list a frame's boxes
    together); re-reads it when the path, inode, size or mtime changes."""

    def __init__(self):
        self.key, self.rgb = None, None

    def get(self, path):
        st = os.stat(path)
        key = (path, st.st_ino, st.st_size, st.st_mtime_ns)
        if key != self.key:
            from PIL import Image
            with Image.open(path) as im:
                self.rgb = np.asarray(im.convert("RGB"))
            self.key = key
        return self.rgb


# --- one line ------------------------------------------------------------------

def parse_line(text, line_no, base):
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as e:
        raise ManifestError(line_no, None, f"not JSON ({e.msg} at column {e.colno})")
    if not isinstance(obj, dict):
        raise ManifestError(line_no, None, f"not a JSON object but {type(obj).__name__}")
    ident = obj.get("id")
    if "id" not in obj or isinstance(ident, (dict, list, bool)) or ident is None:
        raise ManifestError(line_no, ident if isinstance(ident, (str, int, float)) else None,
                            'needs "id": a string or a number')
    has_crop, has_image = "crop" in obj, "image" in obj
    if has_crop == has_image:
        raise ManifestError(line_no, ident, 'needs either "image" + "box" or "crop" (exactly one)')
    key = "crop" if has_crop else "image"
    if not isinstance(obj[key], str) or not obj[key]:
        raise ManifestError(line_no, ident, f'"{key}" must be a non-empty path string')
    path = obj[key] if os.path.isabs(obj[key]) else os.path.join(base, obj[key])
    box = None
    if has_image:
        box = obj.get("box")
        if (not isinstance(box, list) or len(box) != 4
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in box)
                or not all(math.isfinite(v) for v in box)):
            raise ManifestError(line_no, ident, '"box" must be [x0, y0, x1, y1], four finite numbers')
        if not (box[2] > box[0] and box[3] > box[1]):
            raise ManifestError(line_no, ident, f'"box" {box} is empty (needs x1 > x0 and y1 > y0)')
    elif "box" in obj:
        raise ManifestError(line_no, ident, '"box" goes with "image", not with "crop"')
    return ident, key, path, box


def label(teacher, cache, ident, key, path, box, args, line_no):
    try:
        rgb = cache.get(path)
    except FileNotFoundError:
        raise ManifestError(line_no, ident, f"{key} {path}: no such file")
    except OSError as e:
        raise ManifestError(line_no, ident, f"{key} {path}: cannot read it as an image ({e})")
    h, w = rgb.shape[:2]
    if box is not None:
        left, top, side = context_square(box, args.scale)
        if left >= w or top >= h or left + side <= 0 or top + side <= 0:
            raise ManifestError(line_no, ident, f'"box" {box} lies outside the {w}x{h} image')
        square = cut_square(rgb, left, top, side, args.pad)
        square_box = [left, top, left + side, top + side]
    else:
        if abs(w - h) > 1:
            raise ManifestError(line_no, ident, f"crop {path} is {w}x{h}, not a square")
        square, square_box = rgb, [0, 0, w, h]
    x = to_input(square)
    if args.save_crops:
        from PIL import Image
        name = re.sub(r"[^A-Za-z0-9._-]", "_", str(ident)) + ".png"
        Image.fromarray((x * 255.0 + 0.5).astype(np.uint8)).save(os.path.join(args.save_crops, name))

    t0 = time.perf_counter()
    world, lm, presence = teacher.run(x)
    mirror = None
    if not args.no_mirror:
        mirror = teacher.run(np.ascontiguousarray(x[:, ::-1]))
    ms = (time.perf_counter() - t0) * 1000.0

    across = across_vector(world)
    fwd = forward_from_across(across)
    theta = theta_crop_deg(fwd)
    out = {
        "id": ident,
        "forward": vec(fwd),
        "theta_crop_deg": round(theta, 3),
        "across": vec(across),
        "presence": round(presence, 6),
        "visibility": {k: round(sigmoid(lm[i, 3]), 6) for k, i in KEY_POINTS.items()},
        "world": [[round(float(c), 4) for c in world[i]] for i in BODY_POINTS],
        "mirror_forward": None, "mirror_theta_crop_deg": None, "mirror_presence": None,
        "mirror_diff_deg": None, "mirror_agrees": None,
        "square": square_box,
        "ms": round(ms, 3),
    }
    if mirror is not None:
        m_world, _, m_presence = mirror
        m_fwd = forward_from_across(across_vector(m_world)) * np.array([-1.0, 1.0, 1.0])
        m_theta = theta_crop_deg(m_fwd)
        diff = angle_between_deg(theta, m_theta)
        out.update({
            "mirror_forward": vec(m_fwd),
            "mirror_theta_crop_deg": round(m_theta, 3),
            "mirror_presence": round(m_presence, 6),
            "mirror_diff_deg": round(diff, 3),
            "mirror_agrees": bool(diff <= args.agree_deg),
        })
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="See the module docstring for the formats.")
    ap.add_argument("manifest", nargs="?", default="-", help="JSON-lines manifest, or - for stdin")
    ap.add_argument("--model", required=True, help="pose_landmark_full.tflite")
    ap.add_argument("--scale", type=float, default=1.25,
                    help="context square side / box height (default 1.25)")
    ap.add_argument("--pad", choices=["edge", "black"], default="edge",
                    help="fill where the square leaves the frame (default edge)")
    ap.add_argument("--agree-deg", type=float, default=45.0,
                    help="mirror_agrees when the two headings differ by at most this")
    ap.add_argument("--no-mirror", action="store_true", help="skip the mirrored run")
    ap.add_argument("--threads", type=int, default=1, help="interpreter threads (default 1)")
    ap.add_argument("--keep-going", action="store_true",
                    help="print an error line for a bad input line and go on")
    ap.add_argument("--save-crops", metavar="DIR",
                    help="also write each 256x256 input as DIR/<id>.png")
    ap.add_argument("--info", action="store_true", help="print the model's tensors and exit")
    args = ap.parse_args()
    if not (args.scale > 0 and math.isfinite(args.scale)):
        ap.error("--scale must be a positive number")

    try:
        teacher = Teacher(args.model, args.threads)
    except ModelError as e:
        print(f"pose_teacher: {e}", file=sys.stderr)
        return 1
    if args.info:
        print(json.dumps(teacher.info()))
        return 0
    if args.save_crops:
        os.makedirs(args.save_crops, exist_ok=True)

    if args.manifest == "-":
        src, base = sys.stdin, os.getcwd()
    else:
        try:
            src = open(args.manifest, encoding="utf-8")
        except OSError as e:
            print(f"pose_teacher: cannot open {args.manifest}: {e.strerror}", file=sys.stderr)
            return 2
        base = os.path.dirname(os.path.abspath(args.manifest))
    cache, failed = ImageCache(), 0
    with src:
        for line_no, text in enumerate(src, 1):
            text = text.strip()
            if not text or text.startswith("#"):
                continue
            try:
                ident, key, path, box = parse_line(text, line_no, base)
                out = label(teacher, cache, ident, key, path, box, args, line_no)
            except ManifestError as e:
                if not args.keep_going:
                    print(f"pose_teacher: {e}", file=sys.stderr)
                    return 2
                failed += 1
                out = {"id": e.ident, "line": e.line_no, "error": e.message}
            sys.stdout.write(json.dumps(out) + "\n")
            sys.stdout.flush()
    if failed:
        print(f"pose_teacher: {failed} line(s) failed", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Pose teacher vs. foot-point motion on a real video (no hand labels).

For frames A..B-1 of VIDEO: decodes each frame (GStreamer), finds persons with
the project's detector (tools/detector_reference.py's decoder on
ssd-mobilenetv2-oidv4.onnx), sends every person box at least --min-height
tall to the pose teacher (tools/pose_teacher.py, run as a subprocess in its
own venv, one JSON line per box, exactly as a Rust caller would), links the
boxes into tracks (greedy IoU), and takes a crude motion label where a track
moves fast enough for long enough (--min-speed box heights per second on
--min-run consecutive frames): the direction of its foot point (box bottom
centre), fitted over --window frames, counted like theta_image (0 = image
right, +90 = image up).

The teacher's heading is put into the image at the foot point with a LEVEL
pinhole camera (horizontal field of view --hfov-deg, principal point at
column --centre-x-frac x width, horizon at row --horizon-frac x height): with
x^ = (u - cx)/f and y^ = (v - horizon)/f, a ground vector (fx, fz) starting
at the foot shows on screen in the direction atan2(y^ fz, fx - x^ fz). Both
videos are filmed from about head height with a roughly level camera; the
two camera numbers are assumptions, see docs/footage.md for their values and
for how much they matter.

--ego-flow compensates a camera moving straight forward (the 1906 film): a
static ground point at pixel (u, v) then moves by k (u - cx, v - horizon)
(v - horizon) per frame (cx: the principal point column, taken as the focus
of expansion), k = speed / (focal x camera height); k is estimated
as the median over all tracked foot points in a +-15-frame window of
dv / (v - horizon)^2 (most people do not walk straight towards or away from
the camera), and subtracted.

Writes OUT/records.jsonl (one line per teacher crop: frame, track, box,
detector score, teacher answer, motion) and prints a summary (also
OUT/summary.json). --analyse-only re-reads OUT/records.jsonl (no decoding,
detection or teacher) so the camera assumptions can be varied cheaply.

Needs the detector venv (numpy, onnxruntime, Pillow: tools/fetch-detector.sh)
to run this script, the teacher venv (tools/fetch-pose-teacher.sh) for the
subprocess, and gst-launch-1.0 with an H.264 decoder (Debian:
gstreamer1.0-tools, -plugins-good, -libav).

vtest.avi frames 350-794 are reserved for independent evaluation: this
script refuses any frame range of vtest.avi past frame 349.
"""
import argparse
import json
import math
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import detector_reference as dr  # noqa: E402

PERSON = 4
VTEST_LAST_USABLE = 349


def frames(video, size, start, end):
    """Yields (index, HxWx3 uint8 RGB) for frames start..end-1 (GStreamer)."""
    w, h = size
    stride = (w * 3 + 3) // 4 * 4
    n = stride * h
    cmd = ["gst-launch-1.0", "-q", "filesrc", f"location={video}", "!", "decodebin",
           "!", "videoconvert", "!", "video/x-raw,format=RGB", "!", "fdsink", "fd=1"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE)
    try:
        i = 0
        while i < end:
            buf = p.stdout.read(n)
            if len(buf) != n:
                if i < end and end != math.inf:
                    print(f"teacher_vs_motion: {video} ends at frame {i} (asked for {end})",
                          file=sys.stderr)
                return
            if i >= start:
                yield i, np.frombuffer(buf, np.uint8).reshape(h, stride)[:, :w * 3].reshape(h, w, 3)
            i += 1
    finally:
        p.kill()
        p.wait()


def box_iou(a, b):
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


class Tracker:
    """Greedy IoU linking; a track survives --max-gap missed frames."""

    def __init__(self, min_iou, max_gap):
        self.min_iou, self.max_gap = min_iou, max_gap
        self.tracks = {}        # id -> (last frame, last box)
        self.next_id = 0

    def step(self, frame, boxes):
        live = {t: v for t, v in self.tracks.items() if frame - v[0] <= self.max_gap + 1}
        pairs = sorted(((box_iou(v[1], b), t, j) for t, v in live.items()
                        for j, b in enumerate(boxes)), reverse=True)
        ids, used = [None] * len(boxes), set()
        for iou, t, j in pairs:
            if iou < self.min_iou or t in used or ids[j] is not None:
                continue
            ids[j] = t
            used.add(t)
        for j, b in enumerate(boxes):
            if ids[j] is None:
                ids[j] = self.next_id
                self.next_id += 1
            self.tracks[ids[j]] = (frame, b)
        return ids


class TeacherProcess:
    def __init__(self, python, script, model):
        self.p = subprocess.Popen([python, script, "--model", model, "--keep-going", "-"],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                  bufsize=1)

    def ask(self, line):
        self.p.stdin.write(json.dumps(line) + "\n")
        self.p.stdin.flush()
        answer = self.p.stdout.readline()
        if not answer:
            sys.exit("teacher_vs_motion: the teacher process ended (see its message above)")
        out = json.loads(answer)
        if "error" in out:
            sys.exit(f"teacher_vs_motion: teacher: line {out['line']}: {out['error']}")
        return out

    def close(self):
        self.p.stdin.close()
        self.p.wait()


def collect(args, out_dir):
    w, h = args.size
    sess_opts = __import__("onnxruntime").SessionOptions()
    sess_opts.intra_op_num_threads = 1
    sess_opts.inter_op_num_threads = 1
    import onnxruntime as ort
    sess = ort.InferenceSession(args.detector, sess_opts, providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0].name
    det_args = argparse.Namespace(mode="per-class", classes=[PERSON], min_score=args.min_score,
                                  iou=0.45, max_detections=100)
    teacher = TeacherProcess(args.teacher_python, args.teacher_script, args.teacher_model)
    tracker = Tracker(args.track_iou, args.max_gap)
    frame_png = os.path.join(out_dir, "frame.png")
    from PIL import Image
    records, n_frames, n_dets, t_det = [], 0, 0, 0.0
    with open(os.path.join(out_dir, "records.jsonl"), "w") as rec_file:
        for idx, rgb in frames(args.video, args.size, args.start, args.end):
            n_frames += 1
            t0 = time.perf_counter()
            outs = dict(zip([o.name for o in sess.get_outputs()],
                            sess.run(None, {inp: dr.preprocess(rgb)})))
            found, boxes, _ = dr.detect(outs["raw_outputs/box_encodings"][0],
                                        outs["raw_outputs/class_predictions"][0], det_args)
            t_det += time.perf_counter() - t0
            dets = []
            for _, i, score in found:
                x0, y0, x1, y1 = boxes[i]
                b = [max(0.0, x0 * w), max(0.0, y0 * h), min(w, x1 * w), min(h, y1 * h)]
                if b[2] > b[0] and b[3] > b[1]:
                    dets.append((b, float(score)))
            n_dets += len(dets)
            ids = tracker.step(idx, [d[0] for d in dets])
            big = [(t, b, s) for t, (b, s) in zip(ids, dets) if b[3] - b[1] >= args.min_height]
            if not big:
                continue
            # a new name per frame: the teacher keeps the last image it read
            if os.path.exists(frame_png):
                os.remove(frame_png)
            frame_png = os.path.join(out_dir, f"frame-{idx:05d}.png")
            Image.fromarray(rgb).save(frame_png, compress_level=1)
            for t, b, s in big:
                ans = teacher.ask({"id": f"{idx}:{t}", "image": frame_png,
                                   "box": [round(v, 2) for v in b]})
                rec = {"frame": idx, "track": t, "box": [round(v, 2) for v in b],
                       "score": round(s, 4), "teacher": ans}
                records.append(rec)
                rec_file.write(json.dumps(rec) + "\n")
    teacher.close()
    if os.path.exists(frame_png):
        os.remove(frame_png)
    return {"frames": n_frames, "detections": n_dets, "teacher_crops": len(records),
            "detector_ms_per_frame": round(1000 * t_det / max(1, n_frames), 1)}


# --- analysis --------------------------------------------------------------------

def add_motion(records, args):
    """Per record: foot-point velocity (px/frame) from a line fit over the track."""
    w, h = args.size
    by_track = {}
    for r in records:
        by_track.setdefault(r["track"], []).append(r)
    half = args.window // 2
    for rs in by_track.values():
        rs.sort(key=lambda r: r["frame"])
        fr = np.array([r["frame"] for r in rs], float)
        foot = np.array([[(r["box"][0] + r["box"][2]) / 2, r["box"][3]] for r in rs])
        height = np.array([r["box"][3] - r["box"][1] for r in rs])
        for k, r in enumerate(rs):
            sel = np.abs(fr - fr[k]) <= half
            r["motion"] = None
            if sel.sum() < max(3, half + 1):
                continue
            t = fr[sel] - fr[k]
            vel = [float(np.polyfit(t, foot[sel, c], 1)[0]) for c in (0, 1)]
            r["motion"] = {"vel": vel, "foot": foot[k].tolist(),
                           "height": float(np.median(height[sel]))}
    horizon = args.horizon_frac * h
    cx = args.centre_x_frac * w
    if args.ego_flow:
        samples = []
        for r in records:
            m = r["motion"]
            if m and m["foot"][1] - horizon > 0.1 * h:
                samples.append((r["frame"], m["vel"][1] / (m["foot"][1] - horizon) ** 2))
        samples = np.array(samples) if samples else np.zeros((0, 2))
        for r in records:
            m = r["motion"]
            if not m:
                continue
            near = samples[np.abs(samples[:, 0] - r["frame"]) <= 15, 1] if len(samples) else []
            k = float(np.median(near)) if len(near) >= 5 else None
            m["ego_k"] = k
            if k is None:
                r["motion"] = None
                continue
            du = k * (m["foot"][0] - cx) * (m["foot"][1] - horizon)
            dv = k * (m["foot"][1] - horizon) ** 2
            m["vel"] = [m["vel"][0] - du, m["vel"][1] - dv]
    for r in records:
        m = r["motion"]
        if m:
            m["speed_hps"] = math.hypot(*m["vel"]) * args.fps / m["height"]
            m["theta_deg"] = math.degrees(math.atan2(-m["vel"][1], m["vel"][0]))


def walking(records, args):
    """Records on runs of at least --min-run consecutive frames of one track
    whose foot point moves at >= --min-speed box heights per second (a
    jump or a waved arm moves the box for a few frames only)."""
    by_track, out = {}, []
    for r in records:
        by_track.setdefault(r["track"], []).append(r)
    for rs in by_track.values():
        rs.sort(key=lambda r: r["frame"])
        run = []
        for r in rs + [None]:
            ok = (r is not None and r["motion"] is not None
                  and r["motion"]["speed_hps"] >= args.min_speed)
            if ok and (not run or r["frame"] - run[-1]["frame"] <= args.max_gap + 1):
                run.append(r)
                continue
            if len(run) >= args.min_run:
                out += run
            run = [r] if ok else []
    return out


def teacher_image_theta(forward, foot, args):
    w, h = args.size
    f = (w / 2.0) / math.tan(math.radians(args.hfov_deg) / 2.0)
    xh = (foot[0] - args.centre_x_frac * w) / f
    yh = (foot[1] - args.horizon_frac * h) / f
    fx, fz = forward[0], forward[2]
    return math.degrees(math.atan2(yh * fz, fx - xh * fz))


def diff_deg(a, b):
    d = (a - b) % 360.0
    return min(d, 360.0 - d)


def quantiles(v, qs=(0.05, 0.25, 0.5, 0.75, 0.95)):
    return {f"p{int(q * 100)}": round(float(np.quantile(v, q)), 4) for q in qs} if len(v) else {}


def accuracy(errs):
    errs = np.asarray(errs)
    if not len(errs):
        return {"n": 0}
    return {"n": int(len(errs)), "acc22.5": round(float(np.mean(errs <= 22.5)), 3),
            "acc45": round(float(np.mean(errs <= 45.0)), 3),
            "median_err_deg": round(float(np.median(errs)), 1),
            "flips_gt135": round(float(np.mean(errs > 135.0)), 3)}


def analyse(records, args):
    add_motion(records, args)
    pres = np.array([r["teacher"]["presence"] for r in records])
    agree = np.array([bool(r["teacher"]["mirror_agrees"]) for r in records])
    ms = np.array([r["teacher"]["ms"] for r in records])
    moving = walking(records, args)
    subsets = {"all": lambda t: True,
               "presence>=0.5": lambda t: t["presence"] >= 0.5,
               "mirror_agrees": lambda t: bool(t["mirror_agrees"]),
               "presence>=0.5+mirror_agrees": lambda t: t["presence"] >= 0.5
               and bool(t["mirror_agrees"])}
    errs = {k: [] for k in subsets}
    lr, tracks = [], set()
    for r in moving:
        th_t = teacher_image_theta(r["teacher"]["forward"], r["motion"]["foot"], args)
        th_m = r["motion"]["theta_deg"]
        r["teacher_theta_image_deg"] = round(th_t, 3)
        r["err_deg"] = e = diff_deg(th_t, th_m)
        tracks.add(r["track"])
        for k, keep in subsets.items():
            if keep(r["teacher"]):
                errs[k].append(e)
        if abs(math.cos(math.radians(th_m))) >= 0.5:     # sideways walkers
            lr.append(math.copysign(1, r["teacher"]["forward"][0]) ==
                      math.copysign(1, math.cos(math.radians(th_m))))
    confident = pres >= 0.5
    return {
        "teacher_crops": len(records),
        "tracks": len({r["track"] for r in records}),
        "presence": dict(quantiles(pres), frac_ge_0_5=round(float(np.mean(pres >= 0.5)), 3)
                         if len(pres) else 0, frac_ge_0_9=round(float(np.mean(pres >= 0.9)), 3)
                         if len(pres) else 0),
        "mirror_agree_rate": round(float(np.mean(agree)), 3) if len(agree) else None,
        "mirror_agree_rate_presence>=0.5": round(float(np.mean(agree[confident])), 3)
        if confident.any() else None,
        "ms_per_crop_two_runs": dict(quantiles(ms, (0.5, 0.9)),
                                     mean=round(float(np.mean(ms)), 1) if len(ms) else None),
        "moving": dict({"min_speed_box_heights_per_s": args.min_speed, "min_run": args.min_run,
                        "tracks": len(tracks)},
                       **{k: dict(accuracy(v), kept=round(len(v) / max(1, len(moving)), 3))
                          for k, v in errs.items()},
                       sideways_left_right_agree=(round(float(np.mean(lr)), 3), len(lr))
                       if lr else None),
        "camera_assumed": {"hfov_deg": args.hfov_deg, "horizon_frac": args.horizon_frac,
                           "centre_x_frac": args.centre_x_frac,
                           "ego_flow": args.ego_flow},
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("video")
    ap.add_argument("--size", required=True, help="WxH of the video")
    ap.add_argument("--frames", default="0:", help="A:B, 0-based, B exclusive (default all)")
    ap.add_argument("--fps", type=float, required=True)
    ap.add_argument("--out", required=True, help="folder for records.jsonl and summary.json")
    ap.add_argument("--detector", default=".deps/models/ssd-mobilenetv2-oidv4.onnx")
    ap.add_argument("--min-score", type=float, default=0.25, help="detector person score")
    ap.add_argument("--min-height", type=float, default=60, help="px, boxes sent to the teacher")
    ap.add_argument("--track-iou", type=float, default=0.3)
    ap.add_argument("--max-gap", type=int, default=2, help="missed frames a track survives")
    ap.add_argument("--teacher-model", default=".deps/teacher/pose_landmark_full.tflite")
    ap.add_argument("--teacher-python", default=".deps/teacher/venv/bin/python")
    ap.add_argument("--teacher-script", default=os.path.join(HERE, "pose_teacher.py"))
    ap.add_argument("--window", type=int, default=9, help="frames in the foot-point line fit")
    ap.add_argument("--min-speed", type=float, default=0.5,
                    help="box heights per second for a motion label")
    ap.add_argument("--min-run", type=int, default=15,
                    help="consecutive moving frames for a motion label")
    ap.add_argument("--hfov-deg", type=float, default=60.0, help="assumed horizontal FOV")
    ap.add_argument("--horizon-frac", type=float, default=0.5,
                    help="assumed horizon row / image height (level camera)")
    ap.add_argument("--centre-x-frac", type=float, default=0.5,
                    help="assumed principal point (and focus of expansion) column / width")
    ap.add_argument("--ego-flow", action="store_true", help="compensate a forward-moving camera")
    ap.add_argument("--analyse-only", action="store_true", help="re-read OUT/records.jsonl")
    args = ap.parse_args()
    args.size = tuple(int(v) for v in args.size.lower().split("x"))
    a, _, b = args.frames.partition(":")
    args.start, args.end = int(a or 0), (int(b) if b else math.inf)
    if os.path.basename(args.video).startswith("vtest") and args.end - 1 > VTEST_LAST_USABLE:
        sys.exit("teacher_vs_motion: vtest.avi frames 350-794 are reserved for independent "
                 "evaluation; use --frames A:B with B <= 350")
    os.makedirs(args.out, exist_ok=True)
    info = {}
    if not args.analyse_only:
        t0 = time.perf_counter()
        info = collect(args, args.out)
        info["wall_s"] = round(time.perf_counter() - t0, 1)
        with open(os.path.join(args.out, "collect.json"), "w") as f:
            json.dump(info, f)
    else:
        with open(os.path.join(args.out, "collect.json")) as f:
            info = json.load(f)
    with open(os.path.join(args.out, "records.jsonl")) as f:
        records = [json.loads(line) for line in f]
    summary = {"video": os.path.basename(args.video), "frames": args.frames, **info,
               **analyse(records, args)}
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=1)
    with open(os.path.join(args.out, "moving.jsonl"), "w") as f:
        for r in records:
            if "err_deg" in r:
                f.write(json.dumps(r) + "\n")
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Reference decoder for MediaPipe's SSD-MobileNetV2 (Open Images v4) detector.

An independent numpy implementation of what MediaPipe's Objectron object
detection graph (object_detection_oid_v4_cpu.pbtxt) does around the model:

  * ImageToTensorCalculator: the whole frame stretched to 300x300 (no
    letterbox), values v/127.5 - 1. Here the resize is bilinear with
    half-pixel centres (cv2.resize INTER_LINEAR / align_corners=False), in
    float64 with no rounding back to uint8.
  * SsdAnchorsCalculator: 6 layers, scales 0.2..0.95, strides 16..512,
    aspect ratios 1, 2, 0.5, 3, 1/3 (+ the interpolated scale at ratio 1),
    reduce_boxes_in_lowest_layer, fixed_anchor_size false (so each anchor
    carries its own w, h) -> 1917 anchors.
  * TensorsToDetectionsCalculator: boxes as (y_center, x_center, h, w) scaled
    by 10, 10, 5, 5 with exp on the sizes; scores are logits -> sigmoid.
  * NonMaxSuppressionCalculator: greedy, a box is dropped when its IoU with a
    kept box is > the threshold.

Two ways to pick classes (--mode):
  per-class (default): every requested class is thresholded on its own
      sigmoid score and NMS runs per class (a box may be both vehicle and car).
  mediapipe: as the MediaPipe graph: each anchor takes its best class among
      1..23 (0 is background), is kept if >= min score and that class is
      requested, and NMS is class-agnostic (IoU 0.5 by default there).

Usage: detector_reference.py FRAME.png OUT.json --model M.onnx [options]
Needs numpy, onnxruntime and Pillow (tools/fetch-detector.sh puts them in
.deps/venv-detector).
"""
import argparse
import hashlib
import json
import os
import re
import subprocess
import sys

import numpy as np

INPUT_SIZE = 300
NUM_CLASSES = 24
NUM_ANCHORS = 1917
CLASS_NAMES = {4: "person", 18: "vehicle", 23: "car"}

ANCHOR_OPTIONS = dict(
    num_layers=6, min_scale=0.2, max_scale=0.95,
    input_size_height=INPUT_SIZE, input_size_width=INPUT_SIZE,
    anchor_offset_x=0.5, anchor_offset_y=0.5,
    strides=[16, 32, 64, 128, 256, 512],
    aspect_ratios=[1.0, 2.0, 0.5, 3.0, 0.3333],
    reduce_boxes_in_lowest_layer=True,
    interpolated_scale_aspect_ratio=1.0,
    fixed_anchor_size=False,
)
BOX_CODER = dict(box_format="yxhw", y_scale=10.0, x_scale=10.0, h_scale=5.0,
                 w_scale=5.0, apply_exponential_on_box_size=True)


# --- preprocessing -------------------------------------------------------

def _axis_taps(n_in, n_out):
    """Source taps and weights for one axis, half-pixel centres, clamped."""
    scale = n_in / n_out
    pos = (np.arange(n_out, dtype=np.float64) + 0.5) * scale - 0.5
    pos = np.clip(pos, 0.0, n_in - 1)
    i0 = np.floor(pos).astype(np.int64)
    i1 = np.minimum(i0 + 1, n_in - 1)
    return i0, i1, pos - i0


def resize_bilinear(img, out_h, out_w):
    """HxWxC uint8 -> out_h x out_w x C float64 (cv2 INTER_LINEAR geometry)."""
    h, w = img.shape[:2]
    src = img.astype(np.float64)
    y0, y1, wy = _axis_taps(h, out_h)
    x0, x1, wx = _axis_taps(w, out_w)
    rows = src[y0] * (1.0 - wy)[:, None, None] + src[y1] * wy[:, None, None]
    return rows[:, x0] * (1.0 - wx)[None, :, None] + rows[:, x1] * wx[None, :, None]


def preprocess(rgb):
    """HxWx3 uint8 RGB -> 1x3x300x300 float32 in [-1, 1] (NCHW)."""
    x = resize_bilinear(rgb, INPUT_SIZE, INPUT_SIZE) / 127.5 - 1.0
    return np.ascontiguousarray(x.transpose(2, 0, 1)[None]).astype(np.float32)


# --- anchors (SsdAnchorsCalculator) ----------------------------------------

def _scale(min_scale, max_scale, index, count):
    if count == 1:
        return (min_scale + max_scale) * 0.5
    return min_scale + (max_scale - min_scale) * index / (count - 1.0)


def ssd_anchors(o=ANCHOR_OPTIONS):
    """Rows of (x_center, y_center, w, h), normalised, in the model's order."""
    anchors = []
    strides = o["strides"]
    layer = 0
    while layer < o["num_layers"]:
        ratios, scales = [], []
        last = layer
        while last < len(strides) and strides[last] == strides[layer]:
            s = _scale(o["min_scale"], o["max_scale"], last, len(strides))
            if last == 0 and o["reduce_boxes_in_lowest_layer"]:
                ratios += [1.0, 2.0, 0.5]
                scales += [0.1, s, s]
            else:
                for r in o["aspect_ratios"]:
                    ratios.append(r)
                    scales.append(s)
                if o["interpolated_scale_aspect_ratio"] > 0.0:
                    nxt = 1.0 if last == len(strides) - 1 else _scale(
                        o["min_scale"], o["max_scale"], last + 1, len(strides))
                    scales.append(np.sqrt(s * nxt))
                    ratios.append(o["interpolated_scale_aspect_ratio"])
            last += 1
        hs = [s / np.sqrt(r) for s, r in zip(scales, ratios)]
        ws = [s * np.sqrt(r) for s, r in zip(scales, ratios)]
        fh = int(np.ceil(o["input_size_height"] / strides[layer]))
        fw = int(np.ceil(o["input_size_width"] / strides[layer]))
        for y in range(fh):
            for x in range(fw):
                for aw, ah in zip(ws, hs):
                    xc = (x + o["anchor_offset_x"]) / fw
                    yc = (y + o["anchor_offset_y"]) / fh
                    if o["fixed_anchor_size"]:
                        aw, ah = 1.0, 1.0
                    anchors.append((xc, yc, aw, ah))
        layer = last
    return np.array(anchors, dtype=np.float64)


# --- decoding (TensorsToDetectionsCalculator) -------------------------------

def decode_boxes(raw, anchors, c=BOX_CODER):
    """raw Nx4 (y_c, x_c, h, w) -> Nx4 (xmin, ymin, xmax, ymax), normalised."""
    raw = raw.astype(np.float64)
    ax, ay, aw, ah = anchors.T
    yc = raw[:, 0] / c["y_scale"] * ah + ay
    xc = raw[:, 1] / c["x_scale"] * aw + ax
    if c["apply_exponential_on_box_size"]:
        h = np.exp(raw[:, 2] / c["h_scale"]) * ah
        w = np.exp(raw[:, 3] / c["w_scale"]) * aw
    else:
        h = raw[:, 2] / c["h_scale"] * ah
        w = raw[:, 3] / c["w_scale"] * aw
    return np.stack([xc - w / 2, yc - h / 2, xc + w / 2, yc + h / 2], axis=1)


def sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x.astype(np.float64)))


def iou(box, boxes):
    ix0 = np.maximum(box[0], boxes[:, 0])
    iy0 = np.maximum(box[1], boxes[:, 1])
    ix1 = np.minimum(box[2], boxes[:, 2])
    iy1 = np.minimum(box[3], boxes[:, 3])
    inter = np.clip(ix1 - ix0, 0, None) * np.clip(iy1 - iy0, 0, None)
    area = (box[2] - box[0]) * (box[3] - box[1])
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    union = area + areas - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def nms(indices, scores, boxes, iou_threshold, max_keep, margins):
    """Greedy NMS over candidate anchor indices; ties keep the lower index.

    Appends to `margins` how close each IoU compared came to the threshold,
    so a test knows how much numerical slack the fixture has."""
    order = sorted(indices, key=lambda i: (-scores[i], i))
    kept = []
    for i in order:
        if kept:
            overlaps = iou(boxes[i], boxes[kept])
            margins.append(float(np.min(np.abs(overlaps - iou_threshold))))
            if np.any(overlaps > iou_threshold):
                continue
        kept.append(i)
        if len(kept) >= max_keep:
            break
    return kept


def detect(raw_boxes, raw_scores, args):
    anchors = ssd_anchors()
    if len(anchors) != NUM_ANCHORS:
        sys.exit(f"anchor count {len(anchors)}, expected {NUM_ANCHORS}")
    boxes = decode_boxes(raw_boxes, anchors)
    probs = sigmoid(raw_scores)
    found, stats, iou_margins = [], {}, []
    if args.mode == "per-class":
        score_margin = float(np.min(np.abs(probs[:, args.classes] - args.min_score)))
        for c in args.classes:
            cand = np.nonzero(probs[:, c] >= args.min_score)[0].tolist()
            kept = nms(cand, probs[:, c], boxes, args.iou, args.max_detections, iou_margins)
            stats[CLASS_NAMES.get(c, str(c))] = {"candidates": len(cand), "kept": len(kept)}
            found += [(c, i, probs[i, c]) for i in kept]
    else:
        allowed = probs[:, 1:]                      # ignore_classes: 0
        best = np.argmax(allowed, axis=1) + 1       # first maximum wins
        best_score = probs[np.arange(len(probs)), best]
        score_margin = float(np.min(np.abs(best_score - args.min_score)))
        cand = [i for i in range(len(probs))
                if best_score[i] >= args.min_score and best[i] in args.classes]
        kept = nms(cand, best_score, boxes, args.iou, args.max_detections, iou_margins)
        stats["all"] = {"candidates": len(cand), "kept": len(kept)}
        found = [(int(best[i]), i, best_score[i]) for i in kept]
    # Slack: the nearest any score came to min_score, and the nearest any IoU
    # compared in NMS came to nms_iou; a port whose scores and boxes are off by
    # less than these reproduces the same detections.
    stats["min_score_margin"] = round(score_margin, 6)
    stats["min_iou_margin"] = round(min(iou_margins), 6) if iou_margins else None
    found.sort(key=lambda d: (d[0], -d[2], d[1]))
    return found, boxes, stats


# --- I/O ---------------------------------------------------------------------

def extract_frame(video, index, size, out_png):
    """Decodes frame `index` (0-based) of `video` to RGB with GStreamer."""
    from PIL import Image
    w, h = size
    stride = (w * 3 + 3) // 4 * 4            # GStreamer pads RGB rows to 4 bytes
    frame_bytes = stride * h
    cmd = ["gst-launch-1.0", "-q", "filesrc", f"location={video}", "!", "decodebin",
           "!", "videoconvert", "!", "video/x-raw,format=RGB", "!", "fdsink", "fd=1"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE)
    try:
        for _ in range(index):
            if len(p.stdout.read(frame_bytes)) != frame_bytes:
                sys.exit(f"{video} has fewer than {index + 1} frames of {w}x{h}")
        buf = p.stdout.read(frame_bytes)
        if len(buf) != frame_bytes:
            sys.exit(f"{video} has fewer than {index + 1} frames of {w}x{h}")
    finally:
        p.kill()
        p.wait()
    rgb = np.frombuffer(buf, np.uint8).reshape(h, stride)[:, :w * 3].reshape(h, w, 3)
    Image.fromarray(rgb).save(out_png, optimize=True)


def load_rgb(path):
    from PIL import Image
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def draw(rgb, dets, out_png):
    from PIL import Image, ImageDraw
    colours = {4: (255, 40, 40), 18: (40, 120, 255), 23: (255, 220, 0)}
    im = Image.fromarray(rgb)
    d = ImageDraw.Draw(im)
    for det in dets:
        x0, y0, x1, y1 = det["box_px"]
        col = colours.get(det["class_index"], (0, 255, 0))
        d.rectangle([x0, y0, x1, y1], outline=col, width=2)
        d.text((x0 + 2, max(0, y0 - 11)), f"{det['class']} {det['score']:.2f}", fill=col)
    im.save(out_png)


def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("frame", help="input PNG (RGB)")
    ap.add_argument("out", help="output JSON")
    ap.add_argument("--model", required=True, help="the ONNX from tools/fetch-detector.sh")
    ap.add_argument("--min-score", type=float, default=0.5)
    ap.add_argument("--iou", type=float, default=None,
                    help="NMS IoU threshold (default 0.45 per-class, 0.5 mediapipe)")
    ap.add_argument("--classes", default="4,18,23",
                    help="class indices to report (person 4, vehicle 18, car 23)")
    ap.add_argument("--mode", choices=["per-class", "mediapipe"], default="per-class")
    ap.add_argument("--max-detections", type=int, default=100,
                    help="per class (per-class) or in all (mediapipe)")
    ap.add_argument("--threads", type=int, default=1, help="ONNX Runtime intra-op threads")
    ap.add_argument("--draw", metavar="PNG", help="also write the frame with the boxes")
    ap.add_argument("--from-video", metavar="VIDEO",
                    help="first write FRAME from this video (GStreamer decode)")
    ap.add_argument("--frame-index", type=int, default=200, help="0-based, with --from-video")
    ap.add_argument("--video-size", default="768x576", help="WxH, with --from-video")
    args = ap.parse_args()
    args.classes = [int(c) for c in args.classes.split(",") if c]
    if any(not 0 < c < NUM_CLASSES for c in args.classes):
        sys.exit(f"classes must be in 1..{NUM_CLASSES - 1}")
    if args.iou is None:
        args.iou = 0.45 if args.mode == "per-class" else 0.5

    import onnxruntime as ort

    if args.from_video:
        w, h = (int(v) for v in args.video_size.lower().split("x"))
        extract_frame(args.from_video, args.frame_index, (w, h), args.frame)
    rgb = load_rgb(args.frame)
    height, width = rgb.shape[:2]
    x = preprocess(rgb)

    so = ort.SessionOptions()
    so.intra_op_num_threads = args.threads
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(args.model, so, providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0]
    if inp.shape != [1, 3, INPUT_SIZE, INPUT_SIZE]:
        sys.exit(f"unexpected model input {inp.name} {inp.shape}")
    outs = {o.name: v for o, v in zip(sess.get_outputs(), sess.run(None, {inp.name: x}))}
    raw_boxes = outs["raw_outputs/box_encodings"][0]
    raw_scores = outs["raw_outputs/class_predictions"][0]
    if raw_boxes.shape != (NUM_ANCHORS, 4) or raw_scores.shape != (NUM_ANCHORS, NUM_CLASSES):
        sys.exit(f"unexpected outputs {raw_boxes.shape} {raw_scores.shape}")

    found, boxes, stats = detect(raw_boxes, raw_scores, args)
    dets = []
    for c, i, score in found:
        x0, y0, x1, y1 = boxes[i]
        dets.append({
            "class": CLASS_NAMES.get(c, f"class{c}"),
            "class_index": c,
            "score": round(float(score), 6),
            "box_px": [round(float(x0 * width), 3), round(float(y0 * height), 3),
                       round(float(x1 * width), 3), round(float(y1 * height), 3)],
            "box_norm": [round(float(v), 6) for v in (x0, y0, x1, y1)],
            "anchor": int(i),
        })
    doc = {
        "frame": os.path.basename(args.frame),
        "width": width,
        "height": height,
        "model": os.path.basename(args.model),
        "model_sha256": sha256(args.model),
        "params": {
            "mode": args.mode,
            "input": {"name": inp.name, "shape": inp.shape, "layout": "NCHW", "dtype": "float32",
                      "channels": "RGB"},
            "resize": "stretch to 300x300, bilinear, half-pixel centres (cv2 INTER_LINEAR), "
                      "no uint8 rounding",
            "normalise": "v/127.5 - 1",
            "anchors": dict(ANCHOR_OPTIONS, count=NUM_ANCHORS),
            "box_coder": BOX_CODER,
            "score": "sigmoid(logit)",
            "min_score": args.min_score,
            "nms_iou": args.iou,
            "nms": ("per class" if args.mode == "per-class" else "class-agnostic") +
                   ", greedy by score desc, drop if IoU > nms_iou",
            "max_detections": args.max_detections,
            "classes": args.classes,
            "box_px": "[x0, y0, x1, y1] in source-frame pixels, not clipped to the frame",
            "onnxruntime": ort.__version__,
        },
        "input_probe": {
            "mean": round(float(x.mean()), 6),
            "nchw_0_0": [round(float(v), 6) for v in x[0, :, 0, 0]],
            "nchw_150_150": [round(float(v), 6) for v in x[0, :, 150, 150]],
            "nchw_299_299": [round(float(v), 6) for v in x[0, :, 299, 299]],
        },
        "stats": stats,
        "detections": dets,
    }
    text = json.dumps(doc, indent=1)
    # keep lists of numbers on one line
    text = re.sub(r"\[\s+([-+0-9.e,\s]+?)\s+\]",
                  lambda m: "[" + ", ".join(m.group(1).split()).replace(",,", ",") + "]", text)
    with open(args.out, "w") as f:
        f.write(text + "\n")
    if args.draw:
        draw(rgb, dets, args.draw)
    counts = {}
    for d in dets:
        counts[d["class"]] = counts.get(d["class"], 0) + 1
    print(f"{args.frame}: {len(dets)} detections {counts}", file=sys.stderr)


if __name__ == "__main__":
    main()

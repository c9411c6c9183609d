#!/usr/bin/env python3
"""Picture of where a heading model succeeds and fails: one row per sequence
of a dataset folder (crops/*.png + index.csv, as `hde-train gen-synthetic`
writes), six labeled crops each, with the ground-truth heading (green) and the
model's (red) drawn from the crop's centre per the convention of docs/architecture.md ("Angles")
(0 = image right, +pi/2 = image up; an actor walking towards the camera
points down).

    .deps/venv-detector/bin/python tools/heading_views.py \
        --model models/heading-mobilenet-a025.onnx --data runs/data/test \
        --out models/heading-views.png 0 28 24 2 38 20

Pick the sequences with `hde-train eval --per-sequence`. Needs numpy,
Pillow and onnxruntime (all in the detector's venv made by `make setup`).
"""

import argparse
import csv
import math
import sys

import numpy as np
import onnxruntime as ort
from PIL import Image, ImageDraw

SIZE = 192
SHOWN = 6


def arrow(draw, theta, colour):
    x0, y0 = SIZE / 2, SIZE / 2
    x1, y1 = x0 + 60 * math.cos(theta), y0 - 60 * math.sin(theta)
    draw.line([(x0, y0), (x1, y1)], fill=colour, width=4)
    for side in (2.6, -2.6):
        a = theta + side
        draw.line([(x1, y1), (x1 + 14 * math.cos(a), y1 - 14 * math.sin(a))], fill=colour, width=4)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("sequences", nargs="+", type=int)
    a = p.parse_args()

    session = ort.InferenceSession(a.model, providers=["CPUExecutionProvider"])
    rows = [r for r in csv.DictReader(open(f"{a.data}/index.csv")) if r["theta_image"]]
    sheet = Image.new("RGB", (SIZE * SHOWN, SIZE * len(a.sequences)), "white")
    for j, seq in enumerate(a.sequences):
        crops = [r for r in rows if int(r["sequence"]) == seq]
        if not crops:
            sys.exit(f"sequence {seq} has no labeled crops in {a.data}")
        step = max(1, len(crops) // SHOWN)
        for i, r in enumerate(crops[::step][:SHOWN]):
            im = Image.open(f"{a.data}/{r['file']}").convert("RGB")
            x = ((np.asarray(im, dtype=np.float32) - 127.5) / 127.5).transpose(2, 0, 1)[None]
            c, s = session.run(["heading"], {"crop": x})[0][0]
            draw = ImageDraw.Draw(im)
            arrow(draw, float(r["theta_image"]), (40, 200, 60))
            arrow(draw, math.atan2(s, c), (230, 40, 40))
            draw.text((4, 4), f"seq {seq} f{r['frame']}", fill=(255, 255, 255))
            sheet.paste(im, (i * SIZE, j * SIZE))
    sheet.resize((SIZE * SHOWN // 2, SIZE * len(a.sequences) // 2), Image.LANCZOS).save(a.out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()

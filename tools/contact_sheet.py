#!/usr/bin/env python3
"""Contact sheets of a labelled dataset: each labelled crop with its label
drawn as an arrow, for checking labels by eye.

Usage:
  .deps/teacher/venv/bin/python tools/contact_sheet.py DIR --out SHEET.png
      [--context] [--sequences 1,5,9] [--every N] [--cols 8] [--rows 8]
      [--size 128]

DIR is a dataset in the trainer's layout (index.csv: file,sequence,frame,
class,theta_image) such as a recording of `hde run --record-tracks`; every
row with a label is drawn, in index order. --context draws the recording's
context crop (context/<same name>, the frame around the actor) instead of
the 192x192 contract crop. The arrow starts at the bottom centre of the
actor (the foot point, where theta_image is defined: 0 = facing image
right, +90 = image up, counter-clockwise on screen) and each tile is
captioned "sequence/frame theta". More sheets than one are written as
SHEET-1.png, SHEET-2.png, ... when the crops do not fit on one.

Needs Pillow (the pose teacher's venv has it: `make teacher`).
"""
import argparse
import csv
import math
import os
import sys

from PIL import Image, ImageDraw


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dir")
    ap.add_argument("--out", required=True)
    ap.add_argument("--context", action="store_true")
    ap.add_argument("--sequences", default="")
    ap.add_argument("--every", type=int, default=1)
    ap.add_argument("--cols", type=int, default=8)
    ap.add_argument("--rows", type=int, default=8)
    ap.add_argument("--size", type=int, default=128)
    a = ap.parse_args()
    wanted = {int(s) for s in a.sequences.split(",") if s.strip()}
    rows = []
    with open(os.path.join(a.dir, "index.csv"), newline="") as f:
        for r in csv.DictReader(f):
            if not r["theta_image"]:
                continue
            if wanted and int(r["sequence"]) not in wanted:
                continue
            rows.append(r)
    rows = rows[:: max(1, a.every)]
    if not rows:
        sys.exit(f"{a.dir}: no labelled crop to draw")
    per = a.cols * a.rows
    sheets = [rows[i:i + per] for i in range(0, len(rows), per)]
    base, ext = os.path.splitext(a.out)
    s = a.size
    for k, sheet in enumerate(sheets):
        img = Image.new("RGB", (a.cols * s, a.rows * (s + 14)), (40, 40, 40))
        d = ImageDraw.Draw(img)
        for i, r in enumerate(sheet):
            name = r["file"]
            if a.context:
                name = name.replace("crops/", "context/", 1)
            tile = Image.open(os.path.join(a.dir, name)).convert("RGB").resize((s, s))
            x0, y0 = (i % a.cols) * s, (i // a.cols) * (s + 14)
            img.paste(tile, (x0, y0))
            t = float(r["theta_image"])
            # The foot point: the crop's bottom centre (the contract crop
            # pads the box to a square around its centre; the context crop
            # is 1.25 x the box height around it).
            fy = y0 + (0.9 if a.context else 0.98) * s
            fx = x0 + 0.5 * s
            L = 0.35 * s
            tx, ty = fx + L * math.cos(t), fy - L * math.sin(t)
            d.line([(fx, fy), (tx, ty)], fill=(255, 40, 40), width=3)
            for side in (-1, 1):
                h = t + math.pi + side * 0.5
                d.line([(tx, ty), (tx + 0.3 * L * math.cos(h), ty - 0.3 * L * math.sin(h))],
                       fill=(255, 40, 40), width=3)
            d.text((x0 + 2, y0 + s), f"{r['sequence']}/{r['frame']} {math.degrees(t):.0f}",
                   fill=(230, 230, 230))
        path = a.out if len(sheets) == 1 else f"{base}-{k + 1}{ext}"
        img.save(path)
        print(path, len(sheet))


if __name__ == "__main__":
    main()

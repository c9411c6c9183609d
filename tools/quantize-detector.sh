#!/usr/bin/env bash
# Quantizes the person / vehicle detector (SSD-MobileNetV2, from
# tools/fetch-detector.sh) to static int8 with ONNX Runtime's own tools
# (onnxruntime.quantization.quantize_static, in the detector's pinned venv)
# and writes DEST (default .deps/models/ssd-mobilenetv2-oidv4.int8.onnx),
# which `[detect] precision = "int8"` (the default) runs.
#
#   tools/quantize-detector.sh [DEST [FP32_MODEL [VIDEO]]]
#
# Calibration: every 5th frame of frames 0-349 of vtest.avi (70 frames;
# 350-794 are reserved for evaluating the heading model and never read),
# decoded by GStreamer as the daemon decodes a file (decodebin, videoconvert
# to RGB), resized and normalised as hde's detector input (bilinear on pixel
# centres to 300x300, (v - 127.5) / 127.5, NCHW).
# Quantization (decision 0011, each choice measured): QDQ, activations
# uint8, weights int8 per channel with reduce_range (7-bit weights: AVX2
# without VNNI saturates u8s8 products otherwise, which lost a tenth of the
# persons), MinMax ranges, every convolution quantized; opset 11 is
# converted to 17 first (per-channel DequantizeLinear needs an axis).
# Idempotent: does nothing when DEST and its stamp (the parameters below)
# are present.
set -euo pipefail
DEST="${1:-.deps/models/ssd-mobilenetv2-oidv4.int8.onnx}"
SRC="${2:-.deps/models/ssd-mobilenetv2-oidv4.onnx}"
VIDEO="${3:-.deps/media/vtest.avi}"
VENV="${VENV:-.deps/venv-detector}"
# What the pinned tools give (checked, not fatal: a note if it differs).
INT8_SHA256="24f3ef2240740878e380035d3b48ed4dda9ffd12e59d038e68ca82f9da7c16ce"
PARAMS="qdq per-channel reduce-range minmax u8s8 opset17 frames0-349/5 v1"
stamp="$DEST.params"
die() { echo "quantize-detector: $*" >&2; exit 1; }

if [ -f "$DEST" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$PARAMS" ]; then
  exit 0
fi
[ -f "$SRC" ] || die "$SRC missing (tools/fetch-detector.sh makes it)"
[ -f "$VIDEO" ] || die "$VIDEO missing (tools/fetch-vtest.sh fetches it)"
[ -x "$VENV/bin/python" ] || die "$VENV missing (tools/fetch-detector.sh makes it)"
command -v gst-launch-1.0 >/dev/null || die "gst-launch-1.0 not found (tools/ensure-system.sh installs GStreamer)"

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
echo "decoding frames 0-349 of $VIDEO for calibration" >&2
gst-launch-1.0 -q filesrc location="$VIDEO" ! decodebin ! videoconvert \
  ! video/x-raw,format=RGB ! identity eos-after=350 ! filesink location="$tmp/frames.rgb" \
  || die "gst-launch-1.0 could not decode $VIDEO"

echo "quantizing $SRC (about 2 minutes)" >&2
"$VENV/bin/python" - "$SRC" "$tmp/frames.rgb" "$tmp/int8.onnx" "$tmp" <<'PY' 2> >(grep -v "^WARNING:root:Please consider" >&2)
import logging, sys
import numpy as np
import onnx
import onnxruntime as ort
from onnx import version_converter
from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod,
                                      QuantFormat, QuantType, quantize_static)
from onnxruntime.quantization.shape_inference import quant_pre_process

src, frames_path, out, tmp = sys.argv[1:5]
W, H, N, FRAMES = 768, 576, 300, 350
raw = np.fromfile(frames_path, dtype=np.uint8)
if raw.size != FRAMES * H * W * 3:
    sys.exit(f"quantize-detector: {raw.size} bytes decoded, expected {FRAMES} frames of {W}x{H} RGB")
raw = raw.reshape(FRAMES, H, W, 3)

def taps(length):
    # hde_vision::detection::Resize: pixel centres, edge clamped.
    s = np.maximum((np.arange(N, dtype=np.float32) + 0.5) * length / N - 0.5, 0)
    i0 = np.minimum(np.floor(s).astype(np.int64), length - 1)
    return i0, np.minimum(i0 + 1, length - 1), (s - i0).astype(np.float32)

(x0, x1, fx), (y0, y1, fy) = taps(W), taps(H)

def preprocess(frame):
    f = frame.astype(np.float32)
    top = f[y0][:, x0] + fx[None, :, None] * (f[y0][:, x1] - f[y0][:, x0])
    bot = f[y1][:, x0] + fx[None, :, None] * (f[y1][:, x1] - f[y1][:, x0])
    v = (top + fy[:, None, None] * (bot - top)) * np.float32(1 / 127.5) - 1
    return np.ascontiguousarray(v.transpose(2, 0, 1)[None], dtype=np.float32)

model = onnx.load(src)
name = model.graph.input[0].name
opset17 = f"{tmp}/opset17.onnx"
onnx.save(version_converter.convert_version(model, 17), opset17)
pre = f"{tmp}/pre.onnx"
quant_pre_process(opset17, pre, skip_symbolic_shape=True)

class Frames(CalibrationDataReader):
    def __init__(self):
        self.it = iter(range(0, FRAMES, 5))
    def get_next(self):
        i = next(self.it, None)
        return None if i is None else {name: preprocess(raw[i])}

logging.getLogger().setLevel(logging.ERROR)
quantize_static(pre, out, Frames(), quant_format=QuantFormat.QDQ, per_channel=True,
                reduce_range=True, activation_type=QuantType.QUInt8,
                weight_type=QuantType.QInt8, calibrate_method=CalibrationMethod.MinMax)
# The result loads, keeps the interface and finds what the float model finds
# on a calibration frame (its person logits agree closely).
x = preprocess(raw[200])
f32 = ort.InferenceSession(src, providers=["CPUExecutionProvider"]).run(None, {name: x})
s = ort.InferenceSession(out, providers=["CPUExecutionProvider"])
q = s.run(None, {name: x})
if [list(o.shape) for o in q] != [[1, 1917, 4], [1, 1917, 24]]:
    sys.exit(f"quantize-detector: unexpected output shapes {[o.shape for o in q]}")
person = (f32[1][0, :, 4], q[1][0, :, 4])
r = np.corrcoef(*person)[0, 1]
print(f"  person logits on frame 200: correlation {r:.4f} with the float model", file=sys.stderr)
if r < 0.98:
    sys.exit(f"quantize-detector: the int8 model disagrees with the float one (r = {r:.4f})")
PY
sha="$(sha256sum "$tmp/int8.onnx" | cut -d' ' -f1)"
[ "$sha" = "$INT8_SHA256" ] \
  || echo "quantize-detector: note: sha256 $sha differs from the expected $INT8_SHA256" >&2
mkdir -p "$(dirname "$DEST")"
cp "$tmp/int8.onnx" "$DEST.part"
mv "$DEST.part" "$DEST"
echo "$PARAMS" > "$stamp"
echo "int8 detector in $DEST (sha256 $sha)" >&2

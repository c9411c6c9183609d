#!/usr/bin/env bash
# Fetches MediaPipe's person/vehicle detector (SSD-MobileNetV2 trained on Open
# Images v4, 24 classes, 300x300 input, 1917 anchors) from the npm package
# @mediapipe/objectron (Apache-2.0) and converts it to ONNX at DEST (default
# .deps/models/ssd-mobilenetv2-oidv4.onnx). Beside DEST it leaves:
#   <stem>.tflite      the model as shipped (fp16 weights)
#   <stem>.labels.txt  its 24-line label map (index 0 is background "???")
#   <stem>.LICENSE     licence note + Apache-2.0 text (the package ships no
#                      LICENSE file; its package.json says Apache-2.0)
# The converter and the reference decoder (tools/detector_reference.py) run
# in a venv at $VENV (default .deps/venv-detector) with pinned wheels.
# Idempotent: does nothing when DEST, its licence and the venv are present.
set -euo pipefail
OBJECTRON_VERSION="0.4.1675468480"
TFLITE_SHA256="d0a5255bf8c4f5a0bc4240741a76c41d5e939f7655078f945f50ab53a9375da6"
# What the pinned converter gives after canonicalising (checked, not fatal).
ONNX_SHA256="bfb816895bb6a1ea5c6b842265a4c0207f7773a27aac7295bb2afb1fc82afa19"
# The whole closure, pinned (tflite2onnx for conversion, onnxruntime to check
# the result, Pillow for the reference decoder's PNG I/O).
PY_PINS=(
  tflite2onnx==0.4.1 tflite==2.18.0 onnx==1.23.2 onnxruntime==1.31.1
  numpy==2.4.6 flatbuffers==25.12.19 protobuf==7.37.0 ml_dtypes==0.7.0
  packaging==26.4 typing_extensions==4.16.0 Pillow==11.3.0
)
DEST="${1:-.deps/models/ssd-mobilenetv2-oidv4.onnx}"
VENV="${VENV:-.deps/venv-detector}"
PYTHON="${PYTHON:-python3}"
stem="${DEST%.onnx}"
die() { echo "fetch-detector: $*" >&2; exit 1; }

# 1. the venv (its own idempotence: a stamp listing the pins)
stamp="$VENV/.hde-pins"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "${PY_PINS[*]}" ]; then
  echo "creating $VENV with ${PY_PINS[*]}" >&2
  rm -rf "$VENV"
  "$PYTHON" -m venv "$VENV" \
    || die "$PYTHON -m venv failed (Debian: apt-get install python3-venv)"
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
    --only-binary=:all: "${PY_PINS[@]}" || die "pip install into $VENV failed"
  echo "${PY_PINS[*]}" > "$stamp"
fi

if [ -f "$DEST" ] && [ -f "$stem.LICENSE" ]; then
  exit 0
fi
command -v npm >/dev/null || die "npm not found (Debian: apt-get install npm)"

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
pkg="@mediapipe/objectron@$OBJECTRON_VERSION"
echo "fetching $pkg (about 33 MB) with npm pack" >&2
(cd "$tmp" && npm pack --silent "$pkg" >/dev/null 2>"$tmp/npm.err") || {
  cat "$tmp/npm.err" >&2
  die "npm pack $pkg failed"
}
tgz="$(ls "$tmp"/mediapipe-objectron-*.tgz 2>/dev/null | head -n 1)"
[ -n "$tgz" ] || die "npm pack left no tarball"
tar -xzf "$tgz" -C "$tmp" package/package.json \
  package/objectron_solution_packed_assets.data \
  package/objectron_solution_packed_assets_loader.js \
  || die "$(basename "$tgz") lacks the packed assets"

# 2. cut the .tflite and the label map out of the packed .data file, at the
# offsets its loader lists (the model starts at byte 184)
"$VENV/bin/python" - "$tmp/package" "$tmp/model.tflite" "$tmp/labels.txt" "$TFLITE_SHA256" <<'PY'
import hashlib, json, re, sys
pkg, out_model, out_labels, want_sha = sys.argv[1:5]
loader = open(f"{pkg}/objectron_solution_packed_assets_loader.js").read()
m = re.search(r"loadPackage\((\{.*?\"remote_package_size\": *\d+\})\)", loader)
if not m:
    sys.exit("fetch-detector: no loadPackage({...}) file table in the loader")
files = {f["filename"]: f for f in json.loads(m.group(1))["files"]}
model = "/third_party/mediapipe/modules/objectron/object_detection_ssd_mobilenetv2_oidv4_fp16.tflite"
labels = "/object_detection_oidv4_labelmap.txt"
for name in (model, labels):
    if name not in files:
        sys.exit(f"fetch-detector: {name} not in the packed assets")
data = open(f"{pkg}/objectron_solution_packed_assets.data", "rb").read()
def cut(name):
    f = files[name]
    return data[f["start"]:f["end"]]
tfl = cut(model)
if files[model]["start"] != 184:
    print(f"fetch-detector: note: model starts at byte {files[model]['start']}, not 184",
          file=sys.stderr)
if tfl[4:8] != b"TFL3":
    sys.exit(f"fetch-detector: no TFL3 magic at byte 4 of the model (got {tfl[4:8]!r})")
sha = hashlib.sha256(tfl).hexdigest()
if sha != want_sha:
    sys.exit(f"fetch-detector: model sha256 {sha}, expected {want_sha}")
lab = cut(labels).decode()
if len(lab.split()) < 24 or lab.splitlines()[4] != "Person":
    sys.exit("fetch-detector: unexpected label map")
open(out_model, "wb").write(tfl)
open(out_labels, "w").write(lab)
PY

# 3. convert (its "float16 not supported/tested" warnings are expected: the
# fp16 weights become fp32 initializers; the result matches TFLite to 4e-5)
echo "converting to ONNX with tflite2onnx" >&2
PYTHONHASHSEED=0 "$VENV/bin/tflite2onnx" "$tmp/model.tflite" "$tmp/raw.onnx" \
  >"$tmp/convert.log" 2>&1 || { cat "$tmp/convert.log" >&2; die "tflite2onnx failed"; }

# 4. canonicalise (tflite2onnx emits initializers and value_info in set order,
# so its bytes vary from run to run), then check that ONNX Runtime loads and
# runs the model, and print its interface
"$VENV/bin/python" - "$tmp/raw.onnx" "$tmp/model.onnx" <<'PY'
import sys
import numpy as np
import onnx
import onnxruntime as ort
m = onnx.load(sys.argv[1])
for field in ("initializer", "value_info"):
    items = sorted(getattr(m.graph, field), key=lambda t: t.name)
    del getattr(m.graph, field)[:]
    getattr(m.graph, field).extend(items)
onnx.checker.check_model(m)
with open(sys.argv[2], "wb") as f:
    f.write(m.SerializeToString(deterministic=True))
s = ort.InferenceSession(sys.argv[2], providers=["CPUExecutionProvider"])
for i in s.get_inputs():
    print(f"  input  {i.name} {i.shape} {i.type}", file=sys.stderr)
for o in s.get_outputs():
    print(f"  output {o.name} {o.shape} {o.type}", file=sys.stderr)
name = s.get_inputs()[0].name
outs = s.run(None, {name: np.zeros((1, 3, 300, 300), np.float32)})
shapes = [list(o.shape) for o in outs]
if shapes != [[1, 1917, 4], [1, 1917, 24]]:
    sys.exit(f"fetch-detector: unexpected output shapes {shapes}")
PY
sha="$(sha256sum "$tmp/model.onnx" | cut -d' ' -f1)"
[ "$sha" = "$ONNX_SHA256" ] \
  || echo "fetch-detector: note: ONNX sha256 $sha differs from the expected $ONNX_SHA256" >&2

mkdir -p "$(dirname "$DEST")"
cp "$tmp/model.tflite" "$stem.tflite"
cp "$tmp/labels.txt" "$stem.labels.txt"
license_text=/usr/share/common-licenses/Apache-2.0
{
  echo "$(basename "$DEST") is converted from object_detection_ssd_mobilenetv2_oidv4_fp16.tflite"
  echo "in the npm package $pkg (Google MediaPipe)."
  echo "The package ships no LICENSE file; its package.json says:"
  grep -E '"(name|version|license|author|homepage)"' "$tmp/package/package.json"
  echo
  echo "The Apache License 2.0 follows."
  echo
  if [ -f "$license_text" ]; then
    cat "$license_text"
  else
    echo "(full text: http://www.apache.org/licenses/LICENSE-2.0)"
  fi
} > "$stem.LICENSE"
cp "$tmp/model.onnx" "$DEST.part"
mv "$DEST.part" "$DEST"
echo "detector in $DEST (sha256 $sha; licence: $stem.LICENSE)" >&2

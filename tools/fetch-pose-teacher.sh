#!/usr/bin/env bash
# Fetches the pose teacher: MediaPipe BlazePose GHUM 3D "full" landmark model
# (pose_landmark_full.tflite, 256x256 RGB input, 39 landmarks) from the npm
# package @mediapipe/pose (Apache-2.0) into DESTDIR (default .deps/teacher),
# and a venv DESTDIR/venv with the TFLite interpreter that runs it
# (tools/pose_teacher.py). In DESTDIR it leaves:
#   pose_landmark_full.tflite          the model as shipped (sha256 pinned)
#   pose_landmark_full.LICENSE         licence note + Apache-2.0 text (the
#                                      package ships no LICENSE file; its
#                                      package.json says Apache-2.0)
#   venv/                              PyPI ai-edge-litert + numpy + Pillow,
#                                      the whole closure pinned
# Idempotent: does nothing when the model, its licence and the venv (with the
# same pins) are present. Needs npm and Python 3 with venv.
set -euo pipefail
POSE_VERSION="0.5.1675469404"
TFLITE_SHA256="e9a5c5cb17f736fafd4c2ec1da3b3d331d6edbe8a0d32395855aeb2cdfd64b9f"
# The whole closure, installed with --no-deps so nothing floats (ai-edge-litert
# needs backports.strenum, flatbuffers, numpy, tqdm, typing-extensions,
# protobuf and ml_dtypes; Pillow reads the PNGs). `pip check` verifies it.
PY_PINS=(
  ai-edge-litert==2.4.1 backports.strenum==1.2.8 flatbuffers==25.12.19
  numpy==2.4.6 tqdm==4.70.2 typing_extensions==4.16.0 protobuf==7.37.0
  ml_dtypes==0.7.0 Pillow==11.3.0
)
DESTDIR="${1:-.deps/teacher}"
VENV="$DESTDIR/venv"
PYTHON="${PYTHON:-python3}"
MODEL="$DESTDIR/pose_landmark_full.tflite"
LICENSE="$DESTDIR/pose_landmark_full.LICENSE"
die() { echo "fetch-pose-teacher: $*" >&2; exit 1; }

# 1. the venv (its own idempotence: a stamp listing the pins)
stamp="$VENV/.hde-pins"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "${PY_PINS[*]}" ]; then
  echo "creating $VENV with ${PY_PINS[*]}" >&2
  rm -rf "$VENV"
  "$PYTHON" -m venv "$VENV" \
    || die "$PYTHON -m venv failed (Debian: apt-get install python3-venv)"
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
    --no-deps --only-binary=:all: "${PY_PINS[@]}" \
    || die "pip install into $VENV failed (ai-edge-litert 2.4.1 has wheels for CPython 3.10-3.13 on x86_64/aarch64 Linux)"
  "$VENV/bin/python" -m pip check --disable-pip-version-check >&2 \
    || die "the pinned closure in $VENV is incomplete (pip check above)"
  echo "${PY_PINS[*]}" > "$stamp"
fi

if [ -f "$MODEL" ] && [ -f "$LICENSE" ]; then
  exit 0
fi
command -v npm >/dev/null || die "npm not found (Debian: apt-get install npm)"

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
pkg="@mediapipe/pose@$POSE_VERSION"
echo "fetching $pkg (about 41 MB) with npm pack" >&2
(cd "$tmp" && npm pack --silent "$pkg" >/dev/null 2>"$tmp/npm.err") || {
  cat "$tmp/npm.err" >&2
  die "npm pack $pkg failed"
}
tgz="$(ls "$tmp"/mediapipe-pose-*.tgz 2>/dev/null | head -n 1)"
[ -n "$tgz" ] || die "npm pack left no tarball"
tar -xzf "$tgz" -C "$tmp" package/package.json package/pose_landmark_full.tflite \
  || die "$(basename "$tgz") lacks package/pose_landmark_full.tflite"
got="$(sha256sum "$tmp/package/pose_landmark_full.tflite" | cut -d' ' -f1)"
[ "$got" = "$TFLITE_SHA256" ] \
  || die "pose_landmark_full.tflite sha256 $got, expected $TFLITE_SHA256"

# 2. check that the pinned interpreter loads it and that its interface is the
# one tools/pose_teacher.py reads
"$VENV/bin/python" - "$tmp/package/pose_landmark_full.tflite" <<'PY'
import sys
from ai_edge_litert.interpreter import Interpreter
it = Interpreter(model_path=sys.argv[1], num_threads=1)
it.allocate_tensors()
got = {d["name"]: list(d["shape"]) for d in it.get_input_details() + it.get_output_details()}
want = {"input_1": [1, 256, 256, 3], "Identity": [1, 195], "Identity_1": [1, 1],
        "Identity_2": [1, 256, 256, 1], "Identity_3": [1, 64, 64, 39], "Identity_4": [1, 117]}
if got != want:
    sys.exit(f"fetch-pose-teacher: unexpected model interface {got}")
PY

mkdir -p "$DESTDIR"
license_text=/usr/share/common-licenses/Apache-2.0
{
  echo "pose_landmark_full.tflite is package/pose_landmark_full.tflite in the npm"
  echo "package $pkg (Google MediaPipe, BlazePose GHUM 3D, full)."
  echo "The package ships no LICENSE file; its package.json says:"
  grep -E '"(name|version|license|author)"' "$tmp/package/package.json"
  echo
  echo "The Apache License 2.0 follows."
  echo
  if [ -f "$license_text" ]; then
    cat "$license_text"
  else
    echo "(not found on this machine: Debian's base-files ships it as"
    echo "$license_text)"
  fi
} > "$LICENSE.part"
mv "$LICENSE.part" "$LICENSE"
cp "$tmp/package/pose_landmark_full.tflite" "$MODEL.part"
chmod 0644 "$MODEL.part"
mv "$MODEL.part" "$MODEL"
echo "pose teacher in $MODEL (sha256 $got; licence: $LICENSE; interpreter: $VENV)" >&2

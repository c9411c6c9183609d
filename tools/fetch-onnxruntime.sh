#!/usr/bin/env bash
# Fetches the ONNX Runtime shared library from the PyPI wheel
# onnxruntime==$ORT_VERSION into $DEST (default .deps/onnxruntime), with its
# licence and third-party notices. Idempotent: does nothing when present.
set -euo pipefail
ORT_VERSION="${ORT_VERSION:-1.31.1}"
DEST="${1:-.deps/onnxruntime}"
LIB="libonnxruntime.so.${ORT_VERSION}"
if [ -f "$DEST/$LIB" ] && [ -f "$DEST/LICENSE" ]; then
  exit 0
fi
PYTHON="${PYTHON:-python3}"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
echo "fetching onnxruntime==${ORT_VERSION} from PyPI" >&2
"$PYTHON" -m pip download --quiet --no-deps --only-binary=:all: \
  --dest "$tmp" "onnxruntime==${ORT_VERSION}"
wheel="$(ls "$tmp"/onnxruntime-*.whl | head -n 1)"
mkdir -p "$DEST"
"$PYTHON" - "$wheel" "$DEST" "$LIB" <<'PY'
import sys, zipfile, os
wheel, dest, lib = sys.argv[1:4]
wanted = {
    f"onnxruntime/capi/{lib}": lib,
    "onnxruntime/LICENSE": "LICENSE",
    "onnxruntime/ThirdPartyNotices.txt": "ThirdPartyNotices.txt",
}
with zipfile.ZipFile(wheel) as z:
    names = set(z.namelist())
    for src, dst in wanted.items():
        if src not in names:
            sys.exit(f"{src} is not in {os.path.basename(wheel)}")
        tmp = os.path.join(dest, dst + ".part")
        with z.open(src) as fi, open(tmp, "wb") as fo:
            fo.write(fi.read())
        os.replace(tmp, os.path.join(dest, dst))
PY
echo "ONNX Runtime ${ORT_VERSION} in $DEST" >&2

#!/usr/bin/env bash
# Fetches the ONNX Runtime shared library from the PyPI wheel
# onnxruntime==$ORT_VERSION into $DEST (default .deps/onnxruntime), with its
# licence and third-party notices. Idempotent: does nothing when present.
#
# ORT_ARCH=arm64 takes the manylinux aarch64 wheel instead of this machine's
# (pip download --platform manylinux_2_28_aarch64; the Debian packages of
# tools/deb.sh); the library's ELF machine is checked against ORT_ARCH.
set -euo pipefail
ORT_VERSION="${ORT_VERSION:-1.31.1}"
ORT_ARCH="${ORT_ARCH:-}"
DEST="${1:-.deps/onnxruntime}"
LIB="libonnxruntime.so.${ORT_VERSION}"
if [ -f "$DEST/$LIB" ] && [ -f "$DEST/LICENSE" ]; then
  exit 0
fi
platform=()
case "$ORT_ARCH" in
  "") ;;
  amd64) platform=(--platform manylinux_2_28_x86_64) ;;
  arm64) platform=(--platform manylinux_2_28_aarch64) ;;
  *) echo "fetch-onnxruntime: ORT_ARCH=$ORT_ARCH: amd64 or arm64" >&2; exit 1 ;;
esac
PYTHON="${PYTHON:-python3}"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
echo "fetching onnxruntime==${ORT_VERSION} ${platform[*]} from PyPI" >&2
"$PYTHON" -m pip download --quiet --no-deps --only-binary=:all: "${platform[@]}" \
  --dest "$tmp" "onnxruntime==${ORT_VERSION}"
wheel="$(ls "$tmp"/onnxruntime-*.whl | head -n 1)"
mkdir -p "$DEST"
"$PYTHON" - "$wheel" "$DEST" "$LIB" "$ORT_ARCH" <<'PY'
import sys, zipfile, os, struct
wheel, dest, lib, arch = sys.argv[1:5]
wanted = {
    f"onnxruntime/capi/{lib}": lib,
    "onnxruntime/LICENSE": "LICENSE",
    "onnxruntime/ThirdPartyNotices.txt": "ThirdPartyNotices.txt",
}
machines = {"amd64": 62, "arm64": 183}  # ELF e_machine: EM_X86_64, EM_AARCH64
with zipfile.ZipFile(wheel) as z:
    names = set(z.namelist())
    for src, dst in wanted.items():
        if src not in names:
            sys.exit(f"{src} is not in {os.path.basename(wheel)}")
        data = z.read(src)
        if dst == lib and arch:
            machine = struct.unpack_from("<H", data, 18)[0]
            if data[:4] != b"\x7fELF" or machine != machines[arch]:
                sys.exit(f"{src} in {os.path.basename(wheel)} is not an {arch} ELF library")
        tmp = os.path.join(dest, dst + ".part")
        with open(tmp, "wb") as fo:
            fo.write(data)
        os.replace(tmp, os.path.join(dest, dst))
PY
echo "ONNX Runtime ${ORT_VERSION} ${ORT_ARCH} in $DEST" >&2

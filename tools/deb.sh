#!/usr/bin/env bash
# Builds the Debian package hde_<version>_<arch>.deb from an hde binary that
# is already built: stages `deploy/install.sh` with DESTDIR and PREFIX=/usr
# (what `make install` installs, the same script), strips the binary, adds
# the package's own files (deploy/debian/: control, maintainer scripts,
# copyright, lintian overrides; a changelog) and runs `dpkg-deb --build`.
# Decision 0010 says why dpkg-deb and not cargo-deb.
#
#   tools/deb.sh amd64   target/release/hde (make build) and .deps/onnxruntime
#   tools/deb.sh arm64   target/aarch64-unknown-linux-gnu/release/hde and
#                        .deps/onnxruntime-arm64 (tools/deb-arm64.sh builds both)
#
# Environment: HDE_BIN and ORT_DIR override those; OUT is the output folder
# (default target/deb); COMPRESS the dpkg-deb compression (default
# "-Zxz -z6", the smallest: 104 s for the amd64 package on a loaded 2-core
# machine; tests/deb.rs passes "-Zzstd -z3", 1.5 s, 28 % larger); SYSROOT (arm64, default .deps/arm64-sysroot) holds
# the arm64 libraries and their shlibs, from which the Depends of the arm64
# package are computed (tools/fetch-arm64-sysroot.sh). The Depends of the
# amd64 package come from dpkg-shlibdeps over this machine's libraries.
# Prints the package's path on stdout.
set -euo pipefail
umask 022

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
ARCH="${1:-}"
OUT="${OUT:-$ROOT/target/deb}"
SYSROOT="${SYSROOT:-$ROOT/.deps/arm64-sysroot}"
ORT_LIB=libonnxruntime.so.1.31.1
die() { echo "deb.sh: error: $*" >&2; exit 1; }

case "$ARCH" in
  amd64)
    HDE_BIN="${HDE_BIN:-$ROOT/target/release/hde}"
    ORT_DIR="${ORT_DIR:-$ROOT/.deps/onnxruntime}"
    STRIP=strip
    ELF_MACHINE="X86-64"
    ;;
  arm64)
    HDE_BIN="${HDE_BIN:-$ROOT/target/aarch64-unknown-linux-gnu/release/hde}"
    ORT_DIR="${ORT_DIR:-$ROOT/.deps/onnxruntime-arm64}"
    STRIP=aarch64-linux-gnu-strip
    ELF_MACHINE="AArch64"
    ;;
  *) die "usage: tools/deb.sh amd64|arm64" ;;
esac
for tool in dpkg-deb dpkg-shlibdeps "$STRIP" readelf gzip; do
  command -v "$tool" >/dev/null || die "$tool is missing (Debian: dpkg-dev, binutils, binutils-aarch64-linux-gnu; tools/ensure-system.sh)"
done
[ -x "$HDE_BIN" ] || die "$HDE_BIN is missing: build it first (make build, or tools/deb-arm64.sh)"
for f in "$HDE_BIN" "$ORT_DIR/$ORT_LIB"; do
  [ -f "$f" ] || die "$f is missing"
  readelf -h "$f" | grep -q "Machine:.*$ELF_MACHINE" || die "$f is not an $ARCH ELF file"
done

VERSION="$(sed -n '/^\[workspace.package\]/,/^\[/s/^version *= *"\(.*\)"/\1/p' "$ROOT/Cargo.toml")"
[ -n "$VERSION" ] || die "no version in [workspace.package] of Cargo.toml"
# Reproducible: every time stamp is the last commit's.
if [ -z "${SOURCE_DATE_EPOCH:-}" ]; then
  SOURCE_DATE_EPOCH="$(git -C "$ROOT" log -1 --format=%ct 2>/dev/null || date +%s)"
fi
export SOURCE_DATE_EPOCH
COMMIT="$(git -C "$ROOT" rev-parse --short=12 HEAD 2>/dev/null || echo unknown)"

mkdir -p "$OUT"
work="$(mktemp -d "$OUT/.stage-$ARCH.XXXXXX")"
trap 'rm -rf "$work"' EXIT
# debhelper's layout, which dpkg-shlibdeps expects: debian/<package>/DEBIAN.
stage="$work/debian/hde"

# 1. The files: what `make install PREFIX=/usr` installs.
DESTDIR="$stage" PREFIX=/usr HDE_BIN="$HDE_BIN" ORT_DIR="$ORT_DIR" \
  "$ROOT/deploy/install.sh" 2>"$work/install.log" || {
  cat "$work/install.log" >&2
  die "deploy/install.sh failed"
}
"$STRIP" --remove-section=.comment --remove-section=.note "$stage/usr/bin/hde"
# ONNX Runtime as the wheel has it (already stripped), less its compiler
# notes; its licence and notices go where Debian keeps documentation.
"$STRIP" --remove-section=.comment "$stage/usr/lib/hde/$ORT_LIB"
doc="$stage/usr/share/doc/hde"
mv "$stage/usr/lib/hde/ONNXRUNTIME-LICENSE" "$stage/usr/lib/hde/ONNXRUNTIME-ThirdPartyNotices.txt" "$doc/"
install -m 0644 "$ROOT/deploy/debian/copyright" "$doc/copyright"
{
  printf 'hde (%s) unstable; urgency=medium\n\n' "$VERSION"
  printf '  * Built from the hde repository at commit %s; its history is the\n' "$COMMIT"
  printf '    git log of that repository.\n\n'
  printf ' -- hde maintainers <hde@example.invalid>  %s\n' \
    "$(LC_ALL=C date -u -R -d "@$SOURCE_DATE_EPOCH")"
} | gzip -9n >"$doc/changelog.gz"
chmod 0644 "$doc/changelog.gz"
install -D -m 0644 "$ROOT/deploy/debian/lintian-overrides" \
  "$stage/usr/share/lintian/overrides/hde"

# 2. Depends: the shared libraries of the binary and of ONNX Runtime (which
# the binary opens with dlopen, so it is not among the binary's NEEDED).
mkdir -p "$stage/DEBIAN"
printf 'Source: hde\n\nPackage: hde\nArchitecture: any\n' >"$work/debian/control"
shlibdeps=(-O "$stage/usr/bin/hde" "$stage/usr/lib/hde/$ORT_LIB")
if [ "$ARCH" = arm64 ]; then
  # No arm64 package is installed here (decision 0010): the libraries and
  # their shlibs files come from the sysroot.
  [ -f "$SYSROOT/shlibs" ] || die "$SYSROOT/shlibs is missing: run tools/fetch-arm64-sysroot.sh"
  cp "$SYSROOT/shlibs" "$work/debian/shlibs.local"
  shlibdeps=(-l"$SYSROOT/usr/lib/aarch64-linux-gnu" -l"$SYSROOT/lib/aarch64-linux-gnu" "${shlibdeps[@]}")
  export DEB_HOST_ARCH=arm64
fi
depends="$(cd "$work" && dpkg-shlibdeps "${shlibdeps[@]}" 2>"$work/shlibdeps.log")" || {
  cat "$work/shlibdeps.log" >&2
  die "dpkg-shlibdeps failed"
}
depends="${depends#shlibs:Depends=}"
[ -n "$depends" ] || die "dpkg-shlibdeps found no dependency"
# systemd-sysusers and systemd-tmpfiles run in the postinst.
depends="$depends, systemd"

# 3. Control files.
installed_size="$(du -sk --apparent-size --exclude=DEBIAN "$stage" | cut -f1)"
sed -e "s/@VERSION@/$VERSION/" -e "s/@ARCH@/$ARCH/" \
  -e "s/@INSTALLED_SIZE@/$installed_size/" -e "s/@DEPENDS@/$depends/" \
  "$ROOT/deploy/debian/control.in" >"$stage/DEBIAN/control"
echo /etc/hde/hde.toml >"$stage/DEBIAN/conffiles"
for s in postinst prerm postrm; do
  install -m 0755 "$ROOT/deploy/debian/$s" "$stage/DEBIAN/$s"
done
(cd "$stage" && find . -path ./DEBIAN -prune -o -type f -printf '%P\0' | sort -z \
  | xargs -0 md5sum) >"$stage/DEBIAN/md5sums"
chmod 0644 "$stage/DEBIAN/control" "$stage/DEBIAN/conffiles" "$stage/DEBIAN/md5sums"
find "$stage" -exec touch -h -d "@$SOURCE_DATE_EPOCH" {} +

# 4. The package.
deb="$OUT/hde_${VERSION}_${ARCH}.deb"
# shellcheck disable=SC2086 # COMPRESS is two options
dpkg-deb --root-owner-group ${COMPRESS:--Zxz -z6} --build "$stage" "$deb.part" >/dev/null
mv "$deb.part" "$deb"
echo "deb.sh: $deb ($(du -k "$deb" | cut -f1) KiB; Depends: $depends)" >&2
echo "$deb"

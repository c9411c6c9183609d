#!/usr/bin/env bash
# Fetches OpenCV's sample video vtest.avi (768x576, 10 fps, 795 frames) from
# Debian's opencv-doc package into DEST (default .deps/media/vtest.avi), with
# the package's copyright file beside it (DEST's folder/opencv-doc.copyright)
# so that the licence travels with the video. Idempotent: does nothing when
# DEST is present. Needs apt-get and dpkg-deb (any Debian); not root: sudo.
set -euo pipefail
PKG="opencv-doc"
# Pinned: Debian 12's opencv-doc; override with OPENCV_DOC_VERSION=... or
# OPENCV_DOC_VERSION= (empty) for whatever apt offers.
PKG_VERSION="${OPENCV_DOC_VERSION-4.6.0+dfsg-12}"
VTEST_SHA256="45cddc9490be69345cbdab64ca583be65987e864ca408038e648db99e10516cf"
DEST="${1:-.deps/media/vtest.avi}"
if [ -f "$DEST" ]; then
  exit 0
fi
die() { echo "fetch-vtest: $*" >&2; exit 1; }
command -v apt-get >/dev/null || die "apt-get not found (needs Debian or a derivative)"
command -v dpkg-deb >/dev/null || die "dpkg-deb not found"
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
spec="$PKG${PKG_VERSION:+=$PKG_VERSION}"
echo "fetching $spec (about 96 MB) with apt-get download" >&2
if ! (cd "$tmp" && apt-get download -qq "$spec" >/dev/null 2>"$tmp/apt.err"); then
  # A fresh machine may not have the package lists yet.
  echo "apt-get download failed; running apt-get update and retrying" >&2
  $SUDO apt-get update -qq
  (cd "$tmp" && apt-get download -qq "$spec" >/dev/null 2>"$tmp/apt.err") || {
    cat "$tmp/apt.err" >&2
    die "could not download $spec (is it in the apt sources? apt-cache policy $PKG)"
  }
fi
deb="$(ls "$tmp"/"$PKG"_*.deb 2>/dev/null | head -n 1)"
[ -n "$deb" ] || die "apt-get download left no $PKG .deb"

doc="./usr/share/doc/$PKG"
video="$doc/examples/data/vtest.avi"
copyright="$doc/copyright"
mkdir -p "$tmp/x"
dpkg-deb --fsys-tarfile "$deb" | tar -x -C "$tmp/x" "$video" "$copyright" \
  || die "$(basename "$deb") has no $video or $copyright"
got="$(sha256sum "$tmp/x/$video" | cut -d' ' -f1)"
if [ "$got" != "$VTEST_SHA256" ]; then
  if [ "$PKG_VERSION" = "4.6.0+dfsg-12" ]; then
    die "vtest.avi sha256 $got, expected $VTEST_SHA256"
  fi
  echo "fetch-vtest: note: vtest.avi sha256 $got differs from 4.6.0+dfsg-12's" >&2
fi

destdir="$(dirname "$DEST")"
mkdir -p "$destdir"
cp "$tmp/x/$copyright" "$destdir/$PKG.copyright"
cp "$tmp/x/$video" "$DEST.part"
mv "$DEST.part" "$DEST"
echo "vtest.avi in $DEST (licence: $destdir/$PKG.copyright)" >&2

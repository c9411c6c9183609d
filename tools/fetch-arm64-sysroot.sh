#!/usr/bin/env bash
# Fetches Debian's arm64 GStreamer development packages with everything
# they depend on, and unpacks them into a sysroot at $DEST (default
# .deps/arm64-sysroot): what the cross-build of the arm64 package links
# against, what qemu-user runs it with (`qemu-aarch64-static -L $DEST`), and
# whose shlibs give the arm64 package its Depends ($DEST/shlibs).
#
# apt-get, the ordinary client, with this machine's sources but a private
# state under $DEST.apt (architecture arm64, an empty dpkg status): apt
# resolves the whole closure as for an empty arm64 system and downloads it
# (about 170 packages, 86 MB). Nothing is installed on this machine and its
# dpkg architectures are left alone. Debian 12's libgstreamer-plugins-base1.0-dev
# cannot be installed for arm64 beside the amd64 one the build needs (they
# conflict), hence a sysroot rather than multiarch (decision 0010).
# Idempotent: does nothing when $DEST/.hde-packages lists the same packages.
set -euo pipefail
DEST="${1:-.deps/arm64-sysroot}"
PACKAGES=(libgstreamer1.0-dev libgstreamer-plugins-base1.0-dev libstdc++6)
mkdir -p "$(dirname "$DEST")"
DEST="$(cd "$(dirname "$DEST")" && pwd)/$(basename "$DEST")"
stamp="$DEST/.hde-packages"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "${PACKAGES[*]}" ]; then
  exit 0
fi
state="$DEST.apt"
mkdir -p "$state/lists/partial" "$state/archives/partial" "$state/cache"
: >"$state/status"
apt_opts=(
  -o APT::Architecture=arm64 -o APT::Architectures::=arm64
  -o Dir::State="$state" -o Dir::State::Lists="$state/lists"
  -o Dir::State::status="$state/status" -o Dir::Cache="$state/cache"
  -o Dir::Cache::archives="$state/archives" -o Debug::NoLocking=1
  -o APT::Sandbox::User=root -o APT::Install-Recommends=false
)
echo "fetching Debian arm64 packages for the sysroot: ${PACKAGES[*]} and their dependencies" >&2
apt-get "${apt_opts[@]}" -qq update
DEBIAN_FRONTEND=noninteractive apt-get "${apt_opts[@]}" -qq -y --download-only \
  install "${PACKAGES[@]}" >/dev/null
rm -rf "$DEST"
mkdir -p "$DEST"
: >"$DEST/shlibs.part"
ctl="$state/control"
for deb in "$state"/archives/*.deb; do
  dpkg-deb -x "$deb" "$DEST"
  rm -rf "$ctl"
  dpkg-deb -e "$deb" "$ctl"
  if [ -f "$ctl/shlibs" ]; then
    cat "$ctl/shlibs" >>"$DEST/shlibs.part"
  fi
done
rm -rf "$ctl"
# Absolute symlinks in the packages (e.g. lib*.so -> /lib/...) point into
# the sysroot, not at this machine's files.
find "$DEST" -type l -lname '/*' | while read -r link; do
  ln -sfn "$DEST$(readlink "$link")" "$link"
done
# One line per library (udeb lines are for the installer).
grep -v '^udeb:' "$DEST/shlibs.part" | sort -u >"$DEST/shlibs"
rm -f "$DEST/shlibs.part" "$state"/archives/*.deb
echo "${PACKAGES[*]}" >"$stamp"
echo "arm64 sysroot in $DEST ($(du -sm "$DEST" | cut -f1) MB, $(wc -l <"$DEST/shlibs") shared libraries with shlibs)" >&2

#!/usr/bin/env bash
# Installs hde as a systemd service: the binary, the ONNX Runtime library
# with its licence, the default model, the person / vehicle detector with
# its licence, the config, the unit, its sysusers and tmpfiles entries.
#
#   deploy/install.sh               install (make install)
#   deploy/install.sh --uninstall   remove what it installed (make uninstall)
#
# Environment: DESTDIR (staging root, default none), PREFIX (default
# /usr/local), HDE_BIN (default target/release/hde), ORT_DIR (default
# .deps/onnxruntime; tools/deb.sh passes another architecture's).
# Idempotent: an edited /etc/hde/hde.toml is never overwritten (the new
# default goes beside it as hde.toml.new). The `hde` user is created, and
# systemd told, only when DESTDIR is empty.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PREFIX="${PREFIX:-/usr/local}"
PREFIX="${PREFIX%/}"
DESTDIR="${DESTDIR:-}"
DESTDIR="${DESTDIR%/}"
HDE_BIN="${HDE_BIN:-$ROOT/target/release/hde}"
ORT_VERSION=1.31.1
ORT_DIR="${ORT_DIR:-$ROOT/.deps/onnxruntime}"
ORT_LIB="libonnxruntime.so.$ORT_VERSION"
MODEL=heading-mobilenet-a025
DETECTOR_DIR="$ROOT/.deps/models"
DETECTOR=ssd-mobilenetv2-oidv4

# The daemon finds the library and the model beside its executable:
# <bin>/../lib/hde/ and <bin>/../share/hde/models/ (daemon/src/paths.rs).
BINDIR="$PREFIX/bin"
LIBDIR="$PREFIX/lib/hde"
MODELDIR="$PREFIX/share/hde/models"
DOCDIR="$PREFIX/share/doc/hde"
CONFDIR=/etc/hde
# systemd reads units, sysusers.d and tmpfiles.d below /usr/lib and
# /usr/local/lib, and always below /etc.
case "$PREFIX" in
  /usr | /usr/local) SYSTEMD_BASE="$PREFIX/lib" ;;
  *) SYSTEMD_BASE=/etc ;;
esac
UNITDIR="$SYSTEMD_BASE/systemd/system"
SYSUSERSDIR="$SYSTEMD_BASE/sysusers.d"
TMPFILESDIR="$SYSTEMD_BASE/tmpfiles.d"

FILES=(
  "$BINDIR/hde"
  "$LIBDIR/$ORT_LIB"
  "$LIBDIR/ONNXRUNTIME-LICENSE"
  "$LIBDIR/ONNXRUNTIME-ThirdPartyNotices.txt"
  "$MODELDIR/$MODEL.onnx"
  "$MODELDIR/$MODEL.md"
  "$MODELDIR/$DETECTOR.onnx"
  "$MODELDIR/$DETECTOR.LICENSE"
  "$DOCDIR/README.md"
  "$UNITDIR/hde.service"
  "$SYSUSERSDIR/hde.conf"
  "$TMPFILESDIR/hde.conf"
)

say() { echo "install.sh: $*" >&2; }
die() { say "error: $*"; exit 1; }
systemd_running() { [ -z "$DESTDIR" ] && [ -d /run/systemd/system ]; }

# put SRC DEST MODE: installs SRC as DEST unless it is already identical.
put() {
  local src="$1" dest="$DESTDIR$2" mode="$3"
  if [ -f "$dest" ] && cmp -s "$src" "$dest"; then
    return 0
  fi
  install -D -m "$mode" "$src" "$dest"
  say "installed $2"
}

uninstall() {
  if systemd_running; then
    systemctl disable --now hde.service 2>/dev/null || true
  fi
  for f in "${FILES[@]}"; do
    if [ -e "$DESTDIR$f" ]; then
      rm -f "$DESTDIR$f"
      say "removed $f"
    fi
  done
  # The config stays if it was edited; the unedited default goes.
  local conf="$DESTDIR$CONFDIR/hde.toml"
  rm -f "$conf.new"
  if [ -f "$conf" ] && cmp -s "$ROOT/deploy/hde.toml" "$conf"; then
    rm -f "$conf"
    say "removed $CONFDIR/hde.toml"
  elif [ -f "$conf" ]; then
    say "kept the edited $CONFDIR/hde.toml"
  fi
  for d in "$LIBDIR" "$MODELDIR" "$PREFIX/share/hde" "$DOCDIR" "$CONFDIR"; do
    rmdir "$DESTDIR$d" 2>/dev/null || true
  done
  if systemd_running; then
    systemctl daemon-reload
  fi
  [ -n "$DESTDIR" ] || say "the user hde was kept (userdel hde removes it)"
}

install_all() {
  [ -x "$HDE_BIN" ] || die "$HDE_BIN is missing: run \`make build\` first"
  [ -f "$ORT_DIR/$ORT_LIB" ] || die "$ORT_DIR/$ORT_LIB is missing: run \`make setup\` first"
  for f in "$ORT_DIR/LICENSE" "$ORT_DIR/ThirdPartyNotices.txt" \
    "$DETECTOR_DIR/$DETECTOR.onnx" "$DETECTOR_DIR/$DETECTOR.LICENSE"; do
    [ -f "$f" ] || die "$f is missing: run \`make setup\` first"
  done
  put "$HDE_BIN" "$BINDIR/hde" 0755
  put "$ORT_DIR/$ORT_LIB" "$LIBDIR/$ORT_LIB" 0644
  put "$ORT_DIR/LICENSE" "$LIBDIR/ONNXRUNTIME-LICENSE" 0644
  put "$ORT_DIR/ThirdPartyNotices.txt" "$LIBDIR/ONNXRUNTIME-ThirdPartyNotices.txt" 0644
  put "$ROOT/models/$MODEL.onnx" "$MODELDIR/$MODEL.onnx" 0644
  put "$ROOT/models/$MODEL.md" "$MODELDIR/$MODEL.md" 0644
  put "$DETECTOR_DIR/$DETECTOR.onnx" "$MODELDIR/$DETECTOR.onnx" 0644
  put "$DETECTOR_DIR/$DETECTOR.LICENSE" "$MODELDIR/$DETECTOR.LICENSE" 0644
  put "$ROOT/README.md" "$DOCDIR/README.md" 0644
  put "$ROOT/deploy/hde.sysusers.conf" "$SYSUSERSDIR/hde.conf" 0644
  put "$ROOT/deploy/hde.tmpfiles.conf" "$TMPFILESDIR/hde.conf" 0644
  # The unit names the installed binary and documentation.
  local unit
  unit="$(mktemp)"
  trap 'rm -f "$unit"' RETURN
  sed "s#/usr/local/#$PREFIX/#g" "$ROOT/deploy/hde.service" >"$unit"
  put "$unit" "$UNITDIR/hde.service" 0644

  # The config: never overwrite an edited one.
  local conf="$DESTDIR$CONFDIR/hde.toml"
  if [ ! -f "$conf" ]; then
    install -D -m 0644 "$ROOT/deploy/hde.toml" "$conf"
    say "installed $CONFDIR/hde.toml"
  elif cmp -s "$ROOT/deploy/hde.toml" "$conf"; then
    rm -f "$conf.new"
  else
    install -m 0644 "$ROOT/deploy/hde.toml" "$conf.new"
    say "kept your edited $CONFDIR/hde.toml; the new default is $CONFDIR/hde.toml.new (compare: diff -u $CONFDIR/hde.toml $CONFDIR/hde.toml.new)"
  fi

  if [ -z "$DESTDIR" ]; then
    if command -v systemd-sysusers >/dev/null; then
      systemd-sysusers "$SYSUSERSDIR/hde.conf"
    elif ! id hde >/dev/null 2>&1; then
      useradd --system --no-create-home --home-dir / --shell /usr/sbin/nologin --groups video hde
      say "created the system user hde"
    fi
    if command -v systemd-tmpfiles >/dev/null; then
      systemd-tmpfiles --create "$TMPFILESDIR/hde.conf"
    fi
  fi
  if systemd_running; then
    systemctl daemon-reload
    say "start it with: systemctl enable --now hde; watch it with: hde top"
  fi
}

case "${1:-}" in
  "") install_all ;;
  --uninstall) uninstall ;;
  -h | --help) sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//' ;;
  *) die "unknown argument $1 (use --uninstall or --help)" ;;
esac

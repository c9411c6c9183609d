#!/usr/bin/env bash
# `make deb-arm64`: the arm64 Debian package, cross-built on an x86-64
# Debian 12 machine, then smoke-tested under qemu-user
# (tools/qemu-smoke.sh). Sets up what is missing first:
#
#   * Debian's gcc-aarch64-linux-gnu, binutils-aarch64-linux-gnu,
#     qemu-user-static and lintian (tools/ensure-system.sh);
#   * the Rust standard library for aarch64-unknown-linux-gnu
#     (`rustup target add`, which downloads it from the Rust project, not
#     from a package registry: a machine that cannot reach it, or has no
#     rustup, cannot build the arm64 package; this script says so and stops);
#   * the arm64 sysroot with GStreamer's -dev packages
#     (tools/fetch-arm64-sysroot.sh, .deps/arm64-sysroot);
#   * ONNX Runtime for aarch64 from the PyPI wheel onnxruntime==1.31.1
#     (tools/fetch-onnxruntime.sh, .deps/onnxruntime-arm64).
#
# Then cross-builds only the hde binary (cargo build --release --target
# aarch64-unknown-linux-gnu -p hde-daemon --bin hde; the linker, pkg-config
# and bindgen pointed at the sysroot here, through target-specific variables,
# not in a .cargo/config that would change everyone's build), packages it
# (tools/deb.sh arm64) and runs the smoke test. Prints the package's path.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
cd "$ROOT"
TARGET=aarch64-unknown-linux-gnu
SYSROOT="${SYSROOT:-$ROOT/.deps/arm64-sysroot}"
ORT_DIR="${ORT_DIR:-$ROOT/.deps/onnxruntime-arm64}"
CARGO="${CARGO:-cargo}"
die() { echo "deb-arm64.sh: error: $*" >&2; exit 1; }
say() { echo "deb-arm64.sh: $*" >&2; }

tools/ensure-system.sh gcc-aarch64-linux-gnu binutils-aarch64-linux-gnu qemu-user-static lintian

if ! rustc --print target-libdir --target "$TARGET" >/dev/null 2>&1 \
  || [ ! -d "$(rustc --print target-libdir --target "$TARGET")" ]; then
  command -v rustup >/dev/null \
    || die "the Rust standard library for $TARGET is missing and there is no rustup to add it: this machine cannot build the arm64 package"
  rustup target add "$TARGET" \
    || die "\`rustup target add $TARGET\` failed (it downloads from the Rust project, not a package registry): this machine cannot build the arm64 package"
fi
tools/fetch-arm64-sysroot.sh "$SYSROOT"
ORT_ARCH=arm64 tools/fetch-onnxruntime.sh "$ORT_DIR"

multiarch="$SYSROOT/usr/lib/aarch64-linux-gnu"
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
# The sysroot's C library and start files, its libraries found by the
# libraries that need them (GStreamer's on GLib's, ...).
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUSTFLAGS="-C link-arg=--sysroot=$SYSROOT -C link-arg=-B$multiarch -C link-arg=-Wl,-rpath-link,$multiarch:$SYSROOT/lib/aarch64-linux-gnu"
export CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc
export AR_aarch64_unknown_linux_gnu=aarch64-linux-gnu-ar
export CFLAGS_aarch64_unknown_linux_gnu="--sysroot=$SYSROOT"
export BINDGEN_EXTRA_CLANG_ARGS_aarch64_unknown_linux_gnu="--sysroot=$SYSROOT"
export PKG_CONFIG_ALLOW_CROSS_aarch64_unknown_linux_gnu=1
export PKG_CONFIG_SYSROOT_DIR_aarch64_unknown_linux_gnu="$SYSROOT"
export PKG_CONFIG_LIBDIR_aarch64_unknown_linux_gnu="$multiarch/pkgconfig:$SYSROOT/usr/share/pkgconfig"
export PKG_CONFIG_PATH_aarch64_unknown_linux_gnu=
say "cross-building hde for $TARGET"
"$CARGO" build --release --target "$TARGET" -p hde-daemon --bin hde

deb="$(tools/deb.sh arm64)"
SYSROOT="$SYSROOT" tools/qemu-smoke.sh "$deb"
echo "$deb"

#!/usr/bin/env bash
# Smoke test of the arm64 package under qemu-user on an x86-64 machine:
# unpacks PACKAGE into a scratch root and runs its own binary with its own
# arm64 ONNX Runtime: `hde --version`, `hde config check` on the packaged
# /etc/hde/hde.toml, and a short synthetic `hde run --frames 30` (every
# stage a process of its own, over iceoryx2; 320x240 at 1 frame a second,
# for the emulation's sake), whose poses must have the right headings.
#
#   tools/qemu-smoke.sh target/deb/hde_<version>_arm64.deb
#
# The libraries come from the sysroot ($SYSROOT, default .deps/arm64-sysroot,
# as QEMU_LD_PREFIX). Everything runs in a private user and mount namespace
# (unshare; this machine's settings are never changed), which gives it:
#   * a binfmt_misc of its own (Linux 6.7 or later) with Debian's rule for
#     qemu-aarch64: `hde run` starts its stages by executing the arm64
#     binary again, so the kernel itself must hand arm64 programs to qemu;
#   * an arm64 /proc/cpuinfo (a Cortex-A72, the emulated CPU: QEMU_CPU):
#     qemu-user before 8.2 passes this machine's x86 one through, and ONNX
#     Runtime's CPU detection (cpuinfo) dies of a NULL pointer parsing it.
# Timings under emulation say nothing about arm64 hardware: none is
# reported.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
DEB="${1:?usage: tools/qemu-smoke.sh PACKAGE.deb}"
SYSROOT="${SYSROOT:-$ROOT/.deps/arm64-sysroot}"
RULE=/usr/lib/binfmt.d/qemu-aarch64.conf
die() { echo "qemu-smoke: error: $*" >&2; exit 1; }
say() { echo "qemu-smoke: $*" >&2; }

if [ "${1:-}" = --inside ]; then
  # In the private namespace: binfmt_misc and /proc/cpuinfo of our own.
  mount -t binfmt_misc binfmt_misc /proc/sys/fs/binfmt_misc
  grep -v '^#' "$RULE" >/proc/sys/fs/binfmt_misc/register
  mount --bind "$2" /proc/cpuinfo
  shift 3
  exec "$@"
fi

[ -f "$DEB" ] || die "$DEB is missing"
[ "$(dpkg-deb --field "$DEB" Architecture)" = arm64 ] || die "$DEB is not an arm64 package"
[ -d "$SYSROOT/usr/lib/aarch64-linux-gnu" ] || die "no sysroot at $SYSROOT (tools/fetch-arm64-sysroot.sh)"
[ -f "$RULE" ] || die "$RULE is missing (Debian: qemu-user-static)"
work="$(mktemp -d "${TMPDIR:-/tmp}/hde-qemu-smoke.XXXXXX")"
n=$$
# iceoryx2 keeps a node counter per prefix (`*.global_mgmt`) after the
# run: the prefix is this script's own, so it goes with the scratch root.
trap 'rm -rf "$work"; rm -f /dev/shm/hdeqemu${n}_*.global_mgmt' EXIT
dpkg-deb -x "$DEB" "$work/root"
bin="$work/root/usr/bin/hde"
version="$(dpkg-deb --field "$DEB" Version)"
cat >"$work/smoke.toml" <<EOF
[instance]
prefix = "qemu_smoke_$n"
iceoryx2_prefix = "hdeqemu${n}_"

# A quarter of the default frame: the emulated renderer is slow.
[synthetic]
width = 320
height = 240
EOF

# The commands, run where arm64 programs execute.
cat >"$work/smoke.sh" <<EOF
set -euo pipefail
export QEMU_LD_PREFIX="$SYSROOT"
unset HDE_ORT_LIB HDE_MODEL HDE_DETECTOR HDE_CONFIG_TOML
cd /
out="\$("$bin" --version)"
echo "hde --version: \$out"
[ "\$out" = "hde $version" ]
out="\$("$bin" config check "$work/root/etc/hde/hde.toml")"
echo "hde config check /etc/hde/hde.toml: \$out"
[ "\$out" = ok ]
timeout 600 "$bin" run --quiet --frames 30 --fps 1 --config "$work/smoke.toml" \
  >"$work/run.out" 2>"$work/run.err" || { cat "$work/run.err"; exit 1; }
EOF

# A Cortex-A72 (ARMv8.0-A with CRC32, the Raspberry Pi 4's core), as
# Linux describes one, for each of this machine's CPUs.
for ((i = 0; i < $(nproc); i++)); do
  printf 'processor\t: %d\nBogoMIPS\t: 108.00\nFeatures\t: fp asimd evtstrm crc32 cpuid\n' "$i"
  printf 'CPU implementer\t: 0x41\nCPU architecture: 8\nCPU variant\t: 0x0\nCPU part\t: 0xd08\nCPU revision\t: 3\n\n'
done >"$work/cpuinfo"
export QEMU_CPU=cortex-a72
unshare --user --map-root-user --mount --fork \
  "$0" --inside "$work/cpuinfo" -- bash "$work/smoke.sh" \
  || die "the smoke test failed (it needs unprivileged user namespaces and Linux 6.7 or later for a binfmt_misc of its own)"

# The run used the packaged arm64 library, and counted every frame.
grep -o 'runtime=[^ ]*' "$work/run.err" | head -n 1 | sed 's/^/hde run: /'
grep -q "runtime=$work/root/usr/bin/../lib/hde/libonnxruntime.so.1.31.1" "$work/run.err" \
  || die "hde run did not load the packaged ONNX Runtime: $(cat "$work/run.err")"
summary="$(tail -n 1 "$work/run.out")"
python3 - "$summary" <<'PY'
import json, sys
s = json.loads(sys.argv[1])
keep = {k: s[k] for k in ("frames", "poses", "restarts", "dropped", "pose_share", "heading_error_deg", "acc_22_5") if k in s}
print("hde run --frames 30 (qemu-user; no timings):", json.dumps(keep))
# Under emulation the stages are far slower than native code: frames still
# in flight when the source ends are counted as dropped (how many depends
# on the machine's load), so every frame must be a pose or dropped, at
# least 5 of them poses, no stage restarted, and the headings right (the
# synthetic scene knows the truth: the median error is 5.6 degrees natively
# on these frames, about 90 for a runtime that computes garbage).
ok = (s.get("frames") == 30 and s.get("restarts") == 0
      and s.get("poses", 0) + s.get("dropped", 0) == 30 and s.get("poses", 0) >= 5
      and s.get("heading_error_deg", {}).get("median", 180) < 22.5)
if not ok:
    sys.exit("qemu-smoke: error: want 30 frames, each a pose or dropped, >= 5 poses, "
             "no restart, median heading error < 22.5 deg")
PY
leftover="$(find /dev/shm /tmp/iceoryx2 -name "*hdeqemu${n}_*" ! -name '*.global_mgmt' 2>/dev/null | wc -l)"
[ "$leftover" -eq 0 ] || die "$leftover iceoryx2 files of the run were left behind"
say "ok: $DEB runs under qemu-user"

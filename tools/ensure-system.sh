#!/usr/bin/env bash
# Installs the Debian packages hde needs to build and test, if missing.
# Idempotent: apt-get runs only when a package is absent.
set -euo pipefail
packages=(
  build-essential   # cc for -sys crates
  pkg-config
  python3-pip       # fetches the ONNX Runtime wheel from PyPI
  fonts-dejavu-core # text in hde-train's report plots
  systemd           # systemd-analyze verify/security of deploy/hde.service (tests/install.rs)
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
# A Python that already has pip (e.g. a pyenv build) makes python3-pip moot.
if python3 -m pip --version >/dev/null 2>&1; then
  missing=("${missing[@]/python3-pip}")
fi
missing=($(printf '%s\n' "${missing[@]}" | sed '/^$/d'))
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
echo "installing Debian packages: ${missing[*]}" >&2
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"

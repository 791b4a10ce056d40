#!/usr/bin/env bash
# Installs the system packages that the `opencv` Cargo feature needs:
# Debian's OpenCV 4.6 development files, plus clang/libclang which the `opencv`
# crate's build script uses to generate its bindings. Idempotent: if everything
# is already there it does nothing and says so.
#
# Needed only for `--features opencv` (real cameras, `momac calibrate`, the
# OpenCV cross-checks). The default build does not use OpenCV.
set -euo pipefail

packages=(libopencv-dev clang libclang-dev)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ "${#missing[@]}" -eq 0 ]; then
  echo "install-opencv: already installed: ${packages[*]} (OpenCV $(pkg-config --modversion opencv4 2>/dev/null || echo '?'))"
  exit 0
fi

sudo=""
if [ "$(id -u)" -ne 0 ]; then
  sudo="sudo"
fi

echo "install-opencv: installing ${missing[*]}"
$sudo apt-get update -q
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends "${missing[@]}"
echo "install-opencv: OpenCV $(pkg-config --modversion opencv4)"

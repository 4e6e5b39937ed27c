#!/usr/bin/env bash
# The Debian packages zraster builds and tests with (clang for the fuzzer, Chromium for the
# playground's browser test, ca-certificates for CMake's HTTPS download of zlib-ng's source);
# installs only those missing.
set -euo pipefail
packages=(g++ make cmake libglm-dev libsimdjson-dev python3 python3-venv ca-certificates clang libclang-rt-14-dev chromium chromium-driver)
# `install-system-deps.sh speed`: also Mesa's EGL and llvmpipe, the speed benchmark's baseline.
[ "${1:-}" = speed ] && packages+=(libegl1 libegl-mesa0 libgl1-mesa-dri)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
sudo=""
[ "$(id -u)" -eq 0 ] || sudo=sudo
echo "installing Debian packages: ${missing[*]}"
$sudo apt-get update -q
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends "${missing[@]}"

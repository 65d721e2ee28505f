#!/usr/bin/env bash
# Installs xtfc's build, test and plotting dependencies from Debian 12's packages.
# Safe to run again: apt-get skips what is already installed, and the package lists are
# refreshed only when some package is missing.
set -euo pipefail

packages=(
  build-essential cmake git pkg-config
  libceres-dev libeigen3-dev libgoogle-glog-dev libgflags-dev libsuitesparse-dev
  libopenblas-dev liblapack-dev libgtest-dev libgmock-dev
  nlohmann-json3-dev libboost-dev
  python3 python3-matplotlib python3-numpy
  strace
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#packages[@]} packages are installed"
  exit 0
fi

sudo=""
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1; then
    sudo="sudo"
  else
    echo "setup: not root and sudo is not available; install as root: ${missing[*]}" >&2
    exit 1
  fi
fi

echo "setup: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -qq
$sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"

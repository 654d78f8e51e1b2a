#!/usr/bin/env bash
# Installs the Debian 12 packages sonospine needs. Idempotent: does nothing when all are present.
# Usage: scripts/install-deps.sh [--print]   (--print lists the packages and exits)
set -euo pipefail

PACKAGES=(
  build-essential cmake ninja-build pkg-config ccache git python3
  libeigen3-dev
  libmujoco-dev libqhull-dev
  libopencv-dev
  libpcl-dev
  libyaml-cpp-dev nlohmann-json3-dev libcli11-dev libspdlog-dev libfmt-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libmodbus-dev libopenigtlink-dev zlib1g-dev libtinyxml2-dev
  chromium
  clang libclang-rt-14-dev
  slurm-wlm munge
)

if [[ "${1:-}" == "--print" ]]; then
  printf '%s\n' "${PACKAGES[@]}"
  exit 0
fi

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [[ ${#missing[@]} -eq 0 ]]; then
  echo "install-deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi

SUDO=""
if [[ $(id -u) -ne 0 ]]; then
  if command -v sudo >/dev/null; then SUDO="sudo"; else
    echo "install-deps: need root to install: ${missing[*]}" >&2; exit 1; fi
fi
echo "install-deps: installing ${#missing[@]} packages: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive

# Packages such as munge and slurm-wlm try to start their services from their
# maintainer scripts. Where no policy-rc.d is in place, add one for the length
# of the install that forbids it (exit 101), so no daemon is left running and
# a container without an init system does not fail the install.
POLICY=/usr/sbin/policy-rc.d
added_policy=0
remove_policy() {
  if [[ $added_policy -eq 1 ]]; then $SUDO rm -f "$POLICY"; fi
}
trap remove_policy EXIT
if [[ ! -e "$POLICY" ]]; then
  printf '#!/bin/sh\nexit 101\n' | $SUDO tee "$POLICY" >/dev/null
  $SUDO chmod 0755 "$POLICY"
  added_policy=1
fi

$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"

#!/usr/bin/env bash
# deps.sh - install the Debian 12 packages cvr needs, only those missing.
#   bash .ci/deps.sh          build + run: compiler, meson, libraries
#   bash .ci/deps.sh --test   also what the test suite uses (curl, python3, Open MPI, clang for the
#                             fuzzers, chromium/npm via tests/browser)
set -euo pipefail
pkgs=(gcc pkg-config meson ninja-build libmicrohttpd-dev libjansson-dev libpng-dev
      libcurl4-openssl-dev zlib1g-dev)
if [ "${1:-}" = "--test" ]; then
  pkgs+=(curl python3 procps psmisc chromium clang libclang-rt-14-dev)   # clang: the libFuzzer stage
  # The distributed renderer's tests (tests/mpi: mpirun -n 3 on this machine).
  pkgs+=(libopenmpi-dev openmpi-bin)
  # Node.js: any install will do (this machine's may not be Debian's, whose
  # npm package conflicts with other nodejs builds).
  command -v node >/dev/null 2>&1 || pkgs+=(nodejs)
  command -v npm >/dev/null 2>&1 || pkgs+=(npm)
fi
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "deps: installing ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

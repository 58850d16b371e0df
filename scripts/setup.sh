#!/usr/bin/env bash
# Installs what badet needs, skipping whatever is already there, and sets PYTHON to the
# interpreter to build and test with. Sourced by demo.sh, test.sh and bench.sh.
set -euo pipefail

BADET_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export BADET_ROOT

say() { printf 'badet setup: %s\n' "$*"; }

apt_packages=(build-essential cmake git libeigen3-dev libceres-dev libnlopt-cxx-dev doctest-dev
              libbenchmark-dev pybind11-dev libcli11-dev nlohmann-json3-dev libstb-dev)
# A Python with its headers is needed; Debian's own only when there is none on PATH.
if ! command -v python3 >/dev/null 2>&1 ||
   ! python3 -c 'import os, sysconfig, sys; sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")))' 2>/dev/null; then
  apt_packages+=(python3 python3-dev python3-venv python3-pip)
fi
# Extra Debian packages a caller needs (CI: clang), space-separated.
read -r -a extra_packages <<< "${BADET_EXTRA_APT_PACKAGES:-}"
apt_packages+=("${extra_packages[@]}")
missing=()
for p in "${apt_packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  say "installing Debian packages: ${missing[*]}"
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
else
  say "Debian packages already installed"
fi

# Python packages go into the interpreter on PATH, or into .venv/ when that interpreter is
# externally managed (PEP 668, as Debian's is).
PYTHON="$(command -v python3)"
if python3 -c 'import os, sysconfig, sys; sys.exit(not os.path.exists(os.path.join(sysconfig.get_path("stdlib"), "EXTERNALLY-MANAGED")))'; then
  if [ ! -x "$BADET_ROOT/.venv/bin/python" ]; then
    say "system Python is externally managed: creating $BADET_ROOT/.venv"
    python3 -m venv "$BADET_ROOT/.venv"
  fi
  PYTHON="$BADET_ROOT/.venv/bin/python"
  say "using $PYTHON (activate with: . .venv/bin/activate)"
fi
export PYTHON

if ! "$PYTHON" -c 'import numpy, pytest, scikit_build_core, pybind11' 2>/dev/null; then
  say "installing Python packages: numpy pytest scikit-build-core pybind11"
  "$PYTHON" -m pip install -q --disable-pip-version-check --root-user-action=ignore numpy pytest scikit-build-core pybind11
else
  say "Python packages already installed"
fi
# TrackEval (the HOTA authors' code) and scipy: the peer of python/tests/test_hota.py. Installed
# without its dependencies, of which its HOTA needs only numpy and scipy.
if ! "$PYTHON" -c 'import scipy, trackeval.metrics' >/dev/null 2>&1; then
  say "installing Python packages: scipy trackeval"
  "$PYTHON" -m pip install -q --disable-pip-version-check --root-user-action=ignore scipy
  "$PYTHON" -m pip install -q --disable-pip-version-check --root-user-action=ignore --no-deps trackeval==1.3.0
fi
# dask.distributed: the test of python/examples/distributed_dask.py (skipped where it is missing).
if ! "$PYTHON" -c 'import dask.distributed' 2>/dev/null; then
  say "installing Python packages: dask[distributed]"
  "$PYTHON" -m pip install -q --disable-pip-version-check --root-user-action=ignore "dask[distributed]"
fi

# Real data: ../shared/data beside the clone unless BADET_DATA_DIR says otherwise.
if [ -z "${BADET_DATA_DIR:-}" ] && [ -d "$BADET_ROOT/../shared/data" ]; then
  BADET_DATA_DIR="$(cd "$BADET_ROOT/../shared/data" && pwd)"
fi
export BADET_DATA_DIR="${BADET_DATA_DIR:-}"
JOBS="$(nproc 2>/dev/null || echo 2)"
export JOBS

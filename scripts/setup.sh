#!/usr/bin/env bash
# Installs what badet needs, skipping whatever is already there, and sets PYTHON to the
# interpreter to build and test with. Sourced by demo.sh, test.sh and bench.sh.
set -euo pipefail

BADET_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export BADET_ROOT

say() { printf 'badet setup: %s\n' "$*"; }

apt_packages=(build-essential cmake git libeigen3-dev libceres-dev libnlopt-cxx-dev doctest-dev
              libbenchmark-dev pybind11-dev libcli11-dev nlohmann-json3-dev libstb-dev)
# libtorch-dev and python3-torch (PyTorch 1.13, CPU): the learned RoI features (badet.learned, the
# badet::torch backend); python3-venv for the venv below that sees Debian's torch. Installed
# without their recommended packages (a hundred more, none of which badet uses).
torch_packages=(libtorch-dev python3-torch python3-venv)
# A Python with its headers is needed; Debian's own only when there is none on PATH.
if ! command -v python3 >/dev/null 2>&1 ||
   ! python3 -c 'import os, sysconfig, sys; sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")))' 2>/dev/null; then
  apt_packages+=(python3 python3-dev python3-venv python3-pip)
fi
# Extra Debian packages a caller needs (CI: clang), space-separated.
read -r -a extra_packages <<< "${BADET_EXTRA_APT_PACKAGES:-}"
apt_packages+=("${extra_packages[@]}")
# The packages among "$@" that are not installed, one per line.
not_installed() {
  local p
  for p in "$@"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || echo "$p"
  done
}
mapfile -t missing < <(not_installed "${apt_packages[@]}")
mapfile -t missing_torch < <(not_installed "${torch_packages[@]}")
if ((${#missing[@]} + ${#missing_torch[@]})); then
  say "installing Debian packages: ${missing[*]} ${missing_torch[*]}"
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  $SUDO apt-get update -qq
  if ((${#missing[@]})); then
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
  fi
  if ((${#missing_torch[@]})); then
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing_torch[@]}" >/dev/null
  fi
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

# badet.learned needs torch. Debian's python3-torch is for Debian's own Python (/usr/bin/python3):
# when $PYTHON cannot import it, a venv of Debian's Python that sees Debian's packages
# (--system-site-packages) runs the torch parts (TORCH_PYTHON; scripts/test.sh installs the same
# badet wheel into both).
TORCH_PYTHON="$PYTHON"
if ! "$PYTHON" -c 'import torch' 2>/dev/null; then
  if [ ! -x "$BADET_ROOT/.venv-torch/bin/python" ]; then
    say "$PYTHON has no torch: creating $BADET_ROOT/.venv-torch from /usr/bin/python3 (Debian's python3-torch)"
    /usr/bin/python3 -m venv --system-site-packages "$BADET_ROOT/.venv-torch"
  fi
  TORCH_PYTHON="$BADET_ROOT/.venv-torch/bin/python"
  if ! "$TORCH_PYTHON" -c 'import torch, numpy, pytest' 2>/dev/null; then
    say "installing Python packages into .venv-torch: pytest"
    "$TORCH_PYTHON" -m pip install -q --disable-pip-version-check --root-user-action=ignore pytest
  fi
fi
export TORCH_PYTHON

# Real data: ../shared/data beside the clone unless BADET_DATA_DIR says otherwise.
if [ -z "${BADET_DATA_DIR:-}" ] && [ -d "$BADET_ROOT/../shared/data" ]; then
  BADET_DATA_DIR="$(cd "$BADET_ROOT/../shared/data" && pwd)"
fi
export BADET_DATA_DIR="${BADET_DATA_DIR:-}"
JOBS="$(nproc 2>/dev/null || echo 2)"
export JOBS

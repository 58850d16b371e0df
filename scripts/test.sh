#!/usr/bin/env bash
# Sets up, builds and runs every test: C++ through ctest (tests and example runs), Python through
# pytest against the package installed with pip (one wheel, built once, by pip), and the torch
# parts with $TORCH_PYTHON when that is another Python (scripts/setup.sh). Benchmarks are built by
# scripts/bench.sh. Extra CMake arguments: $BADET_CMAKE_ARGS.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
cd "$BADET_ROOT"
build=build/test

echo "badet test: configuring $build"
# shellcheck disable=SC2086
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release "-DCMAKE_CXX_FLAGS_RELEASE=-O2 -DNDEBUG" \
  -DBADET_BUILD_BENCHMARKS=OFF -DBADET_BUILD_PYTHON=OFF \
  ${BADET_DATA_DIR:+-DBADET_DATA_DIR="$BADET_DATA_DIR"} ${BADET_CMAKE_ARGS:-} >/dev/null
echo "badet test: building with $JOBS jobs"
cmake --build "$build" -j "$JOBS"
echo "badet test: running ctest"
ctest --test-dir "$build" --output-on-failure -j "$JOBS"

pip_quiet=(-q --disable-pip-version-check --root-user-action=ignore)
echo "badet test: pip wheel . (the package users get, built once)"
rm -rf build/wheel
"$PYTHON" -m pip wheel -q --disable-pip-version-check --no-deps --no-build-isolation -w build/wheel .
"$PYTHON" -m pip install "${pip_quiet[@]}" --no-deps --force-reinstall build/wheel/badet-*.whl
echo "badet test: pytest against the installed package"
(cd /tmp && "$PYTHON" -c 'import badet, sys; sys.stdout.write("badet " + badet.__version__ + " from " + badet.__file__ + "\n")')
# BADET_BUILD_DIR: the C++ programs some Python tests compare with (examples/learned_features_torch).
export BADET_BUILD_DIR="$BADET_ROOT/$build"
"$PYTHON" -m pytest -q -p no:cacheprovider "$BADET_ROOT/python/tests"
if [ "$TORCH_PYTHON" != "$PYTHON" ]; then
  # The same wheel (one CPython ABI) in the torch venv, or a build from source for its Python.
  echo "badet test: the torch parts (badet.learned, python/examples) with $TORCH_PYTHON"
  if ! "$TORCH_PYTHON" -m pip install "${pip_quiet[@]}" --no-deps --force-reinstall build/wheel/badet-*.whl 2>/dev/null; then
    "$TORCH_PYTHON" -m pip install "${pip_quiet[@]}" scikit-build-core pybind11
    "$TORCH_PYTHON" -m pip install "${pip_quiet[@]}" --no-deps --no-build-isolation .
  fi
  "$TORCH_PYTHON" -m pytest -q -p no:cacheprovider "$BADET_ROOT/python/tests/test_learned.py" \
    "$BADET_ROOT/python/tests/test_examples.py"
fi

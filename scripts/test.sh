#!/usr/bin/env bash
# Sets up, builds and runs every test: C++ through ctest (tests and example runs), Python through
# pytest against the package installed with pip (built once, by pip). Benchmarks are built by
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

echo "badet test: pip install . (the package users get)"
"$PYTHON" -m pip install -q --disable-pip-version-check --root-user-action=ignore --no-build-isolation .
echo "badet test: pytest against the installed package"
(cd /tmp && "$PYTHON" -c 'import badet, sys; sys.stdout.write("badet " + badet.__version__ + " from " + badet.__file__ + "\n")')
"$PYTHON" -m pytest -q -p no:cacheprovider "$BADET_ROOT/python/tests"

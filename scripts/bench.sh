#!/usr/bin/env bash
# Builds the benchmarks in Release and runs them; writes JSON results with the machine's
# description to benchmarks/results/.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
cd "$BADET_ROOT"
build=build/bench
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DBADET_BUILD_TESTS=OFF -DBADET_BUILD_PYTHON=OFF \
  -DBADET_BUILD_EXAMPLES=OFF >/dev/null
cmake --build "$build" -j "$JOBS"
mkdir -p benchmarks/results
for b in "$build"/benchmarks/bench_*; do
  name="$(basename "$b")"
  echo "badet bench: $name"
  "$b" --benchmark_out="benchmarks/results/$name.json" --benchmark_out_format=json "$@"
done

#!/usr/bin/env bash
# Sets up, builds and runs the main job: badet_demo, the BA-Det pipeline on the fixed simulated
# benchmark (20 sequences of 150 frames) with the paper's ablation. Arguments go to badet_demo
# (--seeds A-B, --frames N, ...). Writes build/demo/badet_demo.json and build/demo/pictures/.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
cd "$BADET_ROOT"
build=build/demo

echo "badet demo: building $build (Release)"
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DBADET_BUILD_TESTS=OFF -DBADET_BUILD_BENCHMARKS=OFF \
  -DBADET_BUILD_PYTHON=OFF >/dev/null
cmake --build "$build" -j "$JOBS" --target badet_demo
echo "badet demo: running badet_demo"
"$build/examples/badet_demo/badet_demo" --json "$build/badet_demo.json" --out "$build/pictures" "$@"

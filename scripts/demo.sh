#!/usr/bin/env bash
# Sets up, builds and runs the main job. Until the pipeline exists that is kitti_geometry: the
# geometry core on every real KITTI tracking sequence in the shared data.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
cd "$BADET_ROOT"
build=build/demo

echo "badet demo: building $build (Release)"
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DBADET_BUILD_TESTS=OFF -DBADET_BUILD_BENCHMARKS=OFF \
  -DBADET_BUILD_PYTHON=OFF >/dev/null
cmake --build "$build" -j "$JOBS" --target kitti_geometry
data="${BADET_DATA_DIR:+$BADET_DATA_DIR/kitti-tracking}"
if [ -z "$data" ] || [ ! -d "$data" ]; then
  echo "badet demo: no KITTI tracking data found; set BADET_DATA_DIR to the shared data folder" >&2
  exit 2
fi
echo "badet demo: running kitti_geometry on $data"
"$build/examples/kitti_geometry" --data "$data" "$@"

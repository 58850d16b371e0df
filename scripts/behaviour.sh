#!/usr/bin/env bash
# Checks that a change leaves badet's results as they were: builds the examples in Release, runs
# badet_demo (seeds 0-3, 60 frames), nist_check, bal_solve (every shared BAL file, every badet
# solver that fits it), ransac_eval and kitti_track with --json, and compares the figures with
# scripts/behaviour_diff.py, timings excepted.
#
#   scripts/behaviour.sh snapshot DIR   write the working tree's figures into DIR
#   scripts/behaviour.sh [REF]          compare REF (default HEAD) with the working tree
#
# REF is built from a git worktree in build/behaviour-ref/. Needs ../shared/data or $BADET_DATA_DIR.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
cd "$BADET_ROOT"

if [ -z "${BADET_DATA_DIR:-}" ] || [ ! -d "$BADET_DATA_DIR/bal" ]; then
  echo "behaviour: no data folder (../shared/data or \$BADET_DATA_DIR); nothing to compare" >&2
  exit 2
fi

# snapshot SOURCE BUILD OUT: builds SOURCE's examples in BUILD and writes their JSON into OUT.
snapshot() {
  local source=$1 build=$2 out=$3 data=$BADET_DATA_DIR
  echo "behaviour: building $source in $build (Release)"
  cmake -S "$source" -B "$build" -DCMAKE_BUILD_TYPE=Release -DBADET_BUILD_TESTS=OFF \
    -DBADET_BUILD_BENCHMARKS=OFF -DBADET_BUILD_PYTHON=OFF -DBADET_INSTALL=OFF >/dev/null
  cmake --build "$build" -j "$JOBS" --target badet_demo nist_check bal_solve ransac_eval kitti_track
  mkdir -p "$out"
  local bin=$build/examples
  echo "behaviour: badet_demo --seeds 0-3 --frames 60"
  "$bin/badet_demo/badet_demo" --seeds 0-3 --frames 60 --json "$out/demo.json" >/dev/null
  echo "behaviour: nist_check"
  "$bin/nist_check" "$data/nist" --json >"$out/nist.json"
  echo "behaviour: ransac_eval"
  "$bin/ransac_eval/ransac_eval" "$data/ransac" --json >"$out/ransac.json"
  echo "behaviour: kitti_track"
  "$bin/kitti_track" --data "$data/kitti-tracking" --json >"$out/kitti_track.json"
  local file name solver solvers
  for file in "$data"/bal/*.txt; do
    name=$(basename "$file" .txt)
    solvers="schur_dense schur_sparse schur_pcg"
    # The dense solvers factor the full normal matrix: only the smallest problem is within reach.
    [ "$(stat -c %s "$file")" -lt 100000 ] && solvers="$solvers dense_normal dense_qr"
    for solver in $solvers; do
      echo "behaviour: bal_solve $name $solver"
      "$bin/bal_solve/bal_solve" "$file" --solver "$solver" --json >"$out/bal_${name}_$solver.json" 2>/dev/null
    done
  done
}

if [ "${1:-}" = snapshot ]; then
  [ $# -eq 2 ] || { echo "usage: $0 snapshot DIR" >&2; exit 2; }
  snapshot "$BADET_ROOT" build/behaviour "$2"
  exit 0
fi

ref=${1:-HEAD}
worktree=build/behaviour-ref/src
git worktree remove --force "$worktree" 2>/dev/null || rm -rf "$worktree"
git worktree add --detach "$worktree" "$ref" >/dev/null
trap 'git worktree remove --force "$worktree"' EXIT
snapshot "$worktree" build/behaviour-ref/build build/behaviour-ref/snapshot
snapshot "$BADET_ROOT" build/behaviour build/behaviour/snapshot
echo "behaviour: $ref against the working tree"
python3 scripts/behaviour_diff.py build/behaviour-ref/snapshot build/behaviour/snapshot

#!/usr/bin/env bash
# Builds the libFuzzer harnesses of fuzz/ with Clang (ASan + UBSan) and runs each in turn.
#   scripts/fuzz.sh                     every harness for 10^6 executions (the long run)
#   scripts/fuzz.sh --time 15           every harness for 15 s (CI)
#   scripts/fuzz.sh --runs N [NAME...]  the named harnesses (fuzz_bal, ...) for N executions
# Corpora live in build/fuzz/corpus/NAME, seeded on first use from the real data (../shared/data
# or $BADET_DATA_DIR): the BAL, NIST, KITTI and RANSAC files for the readers and RANSAC; the
# harnesses that decode binary input (IoU, tracker, OBA, pipeline) start from libFuzzer's own.
# A finding stops the run with its input saved as build/fuzz/findings/NAME/crash-*, and the
# script exits non-zero. Progress: one line per harness on the terminal and in build/fuzz/fuzz.log.
set -euo pipefail
BADET_EXTRA_APT_PACKAGES="${BADET_EXTRA_APT_PACKAGES:-} clang libclang-rt-14-dev"
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
cd "$BADET_ROOT"

mode=(-runs=1000000)
names=()
while (($#)); do
  case "$1" in
    --time) mode=(-max_total_time="$2"); shift 2 ;;
    --runs) mode=(-runs="$2"); shift 2 ;;
    *) names+=("$1"); shift ;;
  esac
done

build=build/fuzz
echo "badet fuzz: configuring $build (clang++, -O1, ASan + UBSan + libFuzzer)"
CXX=clang++ cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release "-DCMAKE_CXX_FLAGS_RELEASE=-O1" \
  -DBADET_BUILD_FUZZERS=ON -DBADET_BUILD_TESTS=OFF -DBADET_BUILD_EXAMPLES=OFF -DBADET_BUILD_BENCHMARKS=OFF \
  -DBADET_BUILD_PYTHON=OFF -DBADET_INSTALL=OFF >/dev/null
echo "badet fuzz: building with $JOBS jobs"
cmake --build "$build" -j "$JOBS"
if ((${#names[@]} == 0)); then
  for f in fuzz/fuzz_*.cpp; do names+=("$(basename "$f" .cpp)"); done
fi

data="${BADET_DATA_DIR:-$BADET_ROOT/../shared/data}"
# Seeds: copies of real files, small enough for the harness's input length limit.
seed() {
  local name=$1 dir="$build/corpus/$1"
  [ -d "$dir" ] && return 0
  mkdir -p "$dir"
  [ -d "$data" ] || { echo "badet fuzz: no data at $data; $name starts from an empty corpus"; return 0; }
  case "$name" in
    fuzz_bal) cp "$data"/bal/dubrovnik-3-7-pre.txt "$dir/" ;;
    fuzz_nist) cp "$data"/nist/*.dat "$dir/" ;;
    fuzz_kitti_labels) for f in "$data"/kitti-tracking/label_02/*.txt; do head -n 40 "$f" > "$dir/$(basename "$f")"; done ;;
    fuzz_kitti_detections) for f in "$data"/kitti-tracking/detections/pointrcnn_Car/*.txt; do head -n 40 "$f" > "$dir/$(basename "$f")"; done ;;
    fuzz_kitti_tracking_results) for f in "$data"/kitti-tracking/ab3dmot_v1_results/*.txt; do head -n 40 "$f" > "$dir/$(basename "$f")"; done ;;
    fuzz_kitti_calib) cp "$data"/kitti-tracking/calib/*.txt "$dir/" ;;
    fuzz_ransac)
      # The first byte picks the estimator (0 homography, 1 fundamental, 2 essential).
      for f in "$data"/ransac/*/*_pts.txt; do
        for k in 0 1 2; do { printf "%s" "$k"; head -n 48 "$f"; } > "$dir/$k-$(basename "$f")"; done
      done ;;
  esac
}

mkdir -p "$build/findings"
log="$build/fuzz.log"
status=0
for name in "${names[@]}"; do
  seed "$name"
  mkdir -p "$build/findings/$name"
  out="$build/findings/$name/libfuzzer.log"
  start=$(date +%s)
  # -malloc_limit_mb: an allocation past 2 GB is a finding (a count trusted before the data).
  if "$build/fuzz/$name" "${mode[@]}" -max_len=16384 -timeout=10 -rss_limit_mb=3072 -malloc_limit_mb=2048 \
       -artifact_prefix="$build/findings/$name/" -print_final_stats=1 "$build/corpus/$name" >"$out" 2>&1; then
    result="ok"
  else
    result="FINDING (see $out)"
    status=1
  fi
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$out" | grep -o '[0-9]*$' || echo "?")
  line="badet fuzz: $name: $runs executions in $(( $(date +%s) - start )) s, corpus $(ls "$build/corpus/$name" | wc -l) inputs: $result"
  echo "$line"
  echo "$(date -u +%FT%TZ) $line" >> "$log"
done
exit $status

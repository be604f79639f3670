#!/usr/bin/env bash
# A snapshot of what the pipelines write, to check that a refactoring changed no behaviour:
#   tests/bench/behaviour_snapshot.sh BUILD_DIR OUT_DIR [SEQUENCE_CACHE]
# Runs `haustra eval` (both pipelines with both depth models, --light ignore; and with
# --light auto where a light.yaml exists) over the phantom's four motions at 320 x 320 and
# 960 x 720 (rendered once into SEQUENCE_CACHE, default OUT_DIR/../sequences), the long
# 120-frame session and every sequence of ../shared/data. Compare two snapshots with
# tests/bench/compare_snapshots.py A B (timings left out).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
BUILD="$(cd "$1" && pwd)"
OUT="$2"
CACHE="${3:-$OUT/../sequences}"
HAUSTRA="$BUILD/client/haustra"
TUNE="$BUILD/tests/bench/bam_tune"
mkdir -p "$OUT" "$CACHE"
for size in 320 960; do
  for m in 1 2 3 4; do
    if [[ $size == 960 ]]; then name="m${m}_960x720"; else name="m${m}_320x320"; fi
    [[ -f "$CACHE/$name/sequence.yaml" ]] || "$TUNE" "$CACHE" motions="$m" sizes="$size" pipelines=none >/dev/null
  done
done
[[ -f "$CACHE/long_320x320/sequence.yaml" ]] || "$HAUSTRA" synth --out "$CACHE/long_320x320" --motion long \
    --frames 120 --distance-mm 40 --jpeg 85 --no-depth --parallel >/dev/null
seqs=("$CACHE"/m?_*/ "$CACHE/long_320x320/")
for d in "$ROOT"/../shared/data/*/*/; do [[ -f "$d/camera.yaml" ]] && seqs+=("$d"); done
for seq in "${seqs[@]}"; do
  name="$(basename "$seq")"
  runs=("bam near_light ignore" "bam paper ignore" "single-frame near_light ignore" "single-frame paper ignore")
  [[ -f "$seq/light.yaml" ]] && runs+=("bam near_light auto" "single-frame near_light auto")
  for run in "${runs[@]}"; do
    read -r pipe depth light <<<"$run"
    out="$OUT/$name/$pipe-$depth-$light"
    mkdir -p "$OUT/$name"
    "$HAUSTRA" eval "$seq" --pipeline "$pipe" --depth-model "$depth" --light "$light" --out "$out" --quiet \
        > "$out.txt" 2>&1 || echo "$name $run: FAILED (see $out.txt)"
  done
done
echo "snapshot: $OUT"

#!/usr/bin/env bash
# The evaluation suite, one command:
#   tests/eval_suite.sh [BUILD_DIR] [OUT_DIR]
# Renders (once, cached in OUT_DIR/sequences) Xu et al.'s 4 motions at 320 x 320 and 960 x 720
# with noise and JPEG on (the phantom's defaults, JPEG quality 85), runs both pipelines with both
# depth models through `haustra eval` (relative scale, fold 0# fitted: the paper's protocol), then
# a long 120-frame phantom session (LONG=0 skips it), the real sets of ../shared/data/real, and
# prints one summary table (OUT_DIR/summary.txt).
# Environment: SIZES="320 960", MOTIONS="1 2 3 4", PIPELINES="bam single-frame",
# DEPTHS="near_light paper" narrow the matrix.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
BUILD="${1:-$ROOT/build}"
OUT="${2:-$BUILD/eval-suite}"
HAUSTRA="$BUILD/client/haustra"
TUNE="$BUILD/tests/bench/bam_tune"
DATA="$ROOT/../shared/data/real"
SIZES="${SIZES:-320 960}"
MOTIONS="${MOTIONS:-1 2 3 4}"
PIPELINES="${PIPELINES:-bam single-frame}"
DEPTHS="${DEPTHS:-near_light paper}"
[[ -x "$HAUSTRA" ]] || { echo "build the haustra target first: cmake --build $BUILD --target haustra bam_tune" >&2; exit 1; }
mkdir -p "$OUT/sequences"
# Cached renders are reused only if the renderer is the one that made them: a cache from an
# older core/synth silently scores the pipeline on other images (its stamp is the last commit of
# core/synth, plus "+dirty" when core/synth has uncommitted changes).
stamp="$(git -C "$ROOT" log -1 --format=%H -- core/synth 2>/dev/null || echo unknown)"
if [[ -n "$(git -C "$ROOT" status --porcelain -- core/synth 2>/dev/null)" ]]; then stamp="$stamp+dirty"; fi
if [[ "$(cat "$OUT/sequences/.renderer" 2>/dev/null)" != "$stamp" || "$stamp" == *dirty ]]; then
  rm -rf "$OUT/sequences"
  mkdir -p "$OUT/sequences"
  echo "$stamp" > "$OUT/sequences/.renderer"
fi

# Render missing sequences (bam_tune renders and caches; its pipelines=none does no run).
for size in $SIZES; do
  for m in $MOTIONS; do
    if [[ $size == 960 ]]; then name="m${m}_960x720"; else name="m${m}_320x320"; fi
    if [[ ! -f "$OUT/sequences/$name/sequence.yaml" ]]; then
      "$TUNE" "$OUT/sequences" motions="$m" sizes="$size" pipelines=none >/dev/null
    fi
  done
done

summary="$OUT/summary.txt"
printf "%-22s %-12s %-10s %7s %7s %8s %8s %8s %8s\n" sequence pipeline depth matched scored "depth%" "circ%" "trans%" "rot%" | tee "$summary"
row() {  # sequence-dir pipeline depth
  local seq="$1" pipe="$2" depth="$3" name out
  name="$(basename "$seq")"
  out="$OUT/runs/$name/$pipe-$depth"
  "$HAUSTRA" eval "$seq" --pipeline "$pipe" --depth-model "$depth" --light ignore --out "$out" --quiet \
      > "$out.tables.txt" 2>&1 || { echo "$name $pipe $depth: FAILED (see $out.tables.txt)" | tee -a "$summary"; return; }
  /usr/bin/python3 - "$out/report.json" "$name" "$pipe" "$depth" <<'PY' | tee -a "$summary"
import json, sys
path, name, pipe, depth = sys.argv[1:5]
try:
    r = json.load(open(path))
except Exception:
    print(f"{name:22s} {pipe:12s} {depth:10s}   (no report: no ground truth)"); sys.exit()
f, m = r.get("folds", {}), r.get("motion", {})
def pct(v):
    return "-" if v is None else f"{v:.1f}"
print(f"{name:22s} {pipe:12s} {depth:10s} {f.get('matched',0):3d}/{f.get('visible',0):<3d} {f.get('scored_depth',0):7d} "
      f"{pct(f.get('depth_error_pct_mean')) if f.get('scored_depth') else '-':>8s} "
      f"{pct(f.get('circumference_error_pct_mean')) if f.get('scored_circumference') else '-':>8s} "
      f"{pct(m.get('translation_error_pct')):>8s} {pct(m.get('rotation_error_pct')):>8s}")
PY
}
mkdir -p "$OUT/runs"
for size in $SIZES; do
  for m in $MOTIONS; do
    if [[ $size == 960 ]]; then name="m${m}_960x720"; else name="m${m}_320x320"; fi
    mkdir -p "$OUT/runs/$name"
    for pipe in $PIPELINES; do for depth in $DEPTHS; do row "$OUT/sequences/$name" "$pipe" "$depth"; done; done
  done
done
# A long session (LONG=0 skips it): 40 mm forward and back with a 60 deg roll over 120 frames at
# 320 x 320, where references must switch; its trajectory scores (ATE, RPE, travel) matter more
# than the last frame's motion error.
if [[ "${LONG:-1}" != 0 ]]; then
  name="long_320x320"
  if [[ ! -f "$OUT/sequences/$name/sequence.yaml" ]]; then
    "$HAUSTRA" synth --out "$OUT/sequences/$name" --motion long --frames 120 --distance-mm 40 --jpeg 85 \
        --no-depth --parallel > /dev/null
  fi
  mkdir -p "$OUT/runs/$name"
  if [[ " $PIPELINES " == *" bam "* ]]; then
    row "$OUT/sequences/$name" bam near_light
    /usr/bin/python3 - "$OUT/runs/$name/bam-near_light/report.json" <<'PY' | tee -a "$summary"
import json, sys
try:
    t = json.load(open(sys.argv[1]))["trajectory"]
    print(f"  {'':20s} trajectory: ATE (Sim(3)) {t['ate_sim3']['rmse_mm']:.2f} mm, RPE {t['rpe_translation_rmse_mm']:.2f} mm / "
          f"{t['rpe_rotation_rmse_deg']:.2f} deg per frame, travel error {t['travel_error_pct']:.1f} %")
except Exception as e:
    print(f"  (no trajectory scores: {e})")
PY
  fi
fi
for real in "$DATA"/*/; do
  [[ -f "$real/camera.yaml" ]] || continue
  name="$(basename "$real")"
  mkdir -p "$OUT/runs/$name"
  for pipe in $PIPELINES; do row "$real" "$pipe" near_light; done
done
echo "tables per run: $OUT/runs/<sequence>/<pipeline>-<depth>.tables.txt; summary: $summary"

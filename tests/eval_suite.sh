#!/usr/bin/env bash
# The evaluation suite, one command:
#   tests/eval_suite.sh [BUILD_DIR] [OUT_DIR]
# Renders (once, cached in OUT_DIR/sequences) Xu et al.'s 4 motions at 320 x 320 and 960 x 720
# with noise and JPEG on (the phantom's defaults, JPEG quality 85), runs both pipelines with both
# depth models through `haustra eval` (relative scale, fold 0# fitted: the paper's protocol), then
# a long 120-frame phantom session (LONG=0 skips it), the real sets of ../shared/data/real and the
# Blender sets of ../shared/data/blender-dev, and prints two tables into OUT_DIR/summary.txt: the
# paper's errors per run, then the generality table, one row per set in one configuration (bam,
# near_light, --light ignore): lumen found / right, posed, fold recall / precision, the four
# errors and the frame times (evaluation.md, "Front end and coverage").
# Environment: SIZES="320 960", MOTIONS="1 2 3 4", PIPELINES="bam single-frame",
# DEPTHS="near_light paper" narrow the matrix. HELD_OUT=DIR adds to the generality table every
# sequence in DIR (renders of tests/data/scenes/*.json, made outside the repository), named
# "held:NAME": the scenes a change was not developed on.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
BUILD="${1:-$ROOT/build}"
OUT="${2:-$BUILD/eval-suite}"
HAUSTRA="$BUILD/client/haustra"
TUNE="$BUILD/tests/bench/bam_tune"
DATA="$ROOT/../shared/data/real"
BLENDER="$ROOT/../shared/data/blender-dev"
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
generality=()  # "name dir" of every set, in table order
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
    print(f"{name:22s} {pipe:12s} {depth:10s}   (no report)"); sys.exit()
if not r["trajectory"]["has_gt"] and not r["folds"]["available"]:
    print(f"{name:22s} {pipe:12s} {depth:10s}   (no ground truth: front end in the generality table)"); sys.exit()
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
    generality+=("$name $OUT/sequences/$name")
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
  generality+=("$name $OUT/sequences/$name")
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
# The Blender sets (another renderer: poses, fold rings and lumen truth) and the real sets.
for sdir in "$BLENDER"/*/ "$DATA"/*/; do
  [[ -f "$sdir/camera.yaml" ]] || continue
  name="$(basename "$sdir")"
  mkdir -p "$OUT/runs/$name"
  for pipe in $PIPELINES; do row "$sdir" "$pipe" near_light; done
  generality+=("$name ${sdir%/}")
done

# Held-out renders (HELD_OUT): the generality table's configuration only.
if [[ -n "${HELD_OUT:-}" ]]; then
  for sdir in "$HELD_OUT"/*/; do
    [[ -f "$sdir/camera.yaml" ]] || continue
    generality+=("held:$(basename "$sdir") ${sdir%/}")
  done
fi

# The generality table: every set in one configuration (bam, near_light, as above), run here
# when the matrix above left it out.
reports=()
for entry in "${generality[@]}"; do
  name="${entry%% *}" seq="${entry#* }"
  out="$OUT/runs/$name/bam-near_light"
  if [[ ! -f "$out/report.json" ]]; then
    mkdir -p "$OUT/runs/$name"
    "$HAUSTRA" eval "$seq" --pipeline bam --depth-model near_light --light ignore --out "$out" --quiet \
        > "$out.tables.txt" 2>&1 || true
  fi
  reports+=("$name" "$out/report.json")
done
echo | tee -a "$summary"
/usr/bin/python3 - "${reports[@]}" <<'PY' | tee -a "$summary"
import json, sys
args = sys.argv[1:]
print("Generality (bam, near_light, --light ignore; % of frames, of visible GT folds <= 150 mm, of rings >= 8 points)")
print(f"{'set':22s} {'lumen%':>7s} {'right%':>7s} {'posed%':>7s} {'recall%':>8s} {'prec%':>7s} "
      f"{'depth%':>7s} {'circ%':>7s} {'trans%':>7s} {'rot%':>7s} {'med ms':>8s} {'max ms':>8s}")
def num(v, fmt="{:.1f}"):
    return "-" if v is None else fmt.format(v)
for name, path in zip(args[0::2], args[1::2]):
    try:
        r = json.load(open(path))
    except Exception:
        print(f"{name:22s}   FAILED (no report: see {path[:-len('/report.json')]}.tables.txt)")
        continue
    fe, f, m = r["front_end"], r["folds"], r["motion"]
    t = fe["timings"]
    depth = f["depth_error_pct_mean"] if f["available"] and f["scored_depth"] else None
    circ = f["circumference_error_pct_mean"] if f["available"] and f["scored_circumference"] else None
    print(f"{name:22s} {num(fe['lumen_found_pct']):>7s} {num(fe['lumen_right_pct']):>7s} "
          f"{num(fe['posed_pct']):>7s} {num(fe['fold_recall_pct']):>8s} {num(fe['fold_precision_pct']):>7s} "
          f"{num(depth):>7s} {num(circ):>7s} {num(m['translation_error_pct'] if m['available'] else None):>7s} "
          f"{num(m['rotation_error_pct'] if m['available'] else None):>7s} "
          f"{num(t['frame_time_median_ms'], '{:.2f}'):>8s} {num(t['frame_time_max_ms'], '{:.2f}'):>8s}")
PY
echo "tables per run: $OUT/runs/<sequence>/<pipeline>-<depth>.tables.txt; summary: $summary"

#!/usr/bin/env bash
# bench/error.sh [OUTDIR]: image error against run time. A benchmark, not a
# test: nothing here passes or fails.
#
# Every knob that buys speed with accuracy, one at a time, on one data set:
# the sample step (STEPS), early ray termination (ERTS, at step 0.5), and on
# the GPU the filter (hw: 9-bit hardware weights, sw: the CPU's arithmetic).
# Each variant renders ERR_FRAMES frames of the orbit with STRUCT; its ms per
# frame comes from the same run, its error from comparing every frame with
# the reference: the OpenMP backend's naive renderer (it skips nothing) at
# REF_STEP, no ERT. `essbench compare` gives RMSE, PSNR and the largest
# channel difference; the table shows the mean RMSE, the lowest PSNR and the
# largest difference over the frames.
#
# Environment: BACKEND (omp; cuda for the GPU), SET (a datasets.txt id,
# default nbody256), SIZE (512x512), ERR_FRAMES (4), STRUCT (grid), STEPS
# ("0.25 0.5 1 2"), ERTS ("0.99 0.95"), FILTERS (cuda: "hw sw"; the CPU
# always samples in software), REF_STEP (0.25), THREADS (omp: all cores),
# DATA_DIR (out/bench-data), KEEP_IMAGES (1: keep the frames). Appends the table to OUTDIR/error-results.md
# (default OUTDIR out/bench-error).
set -euo pipefail
OUTDIR=${1:-out/bench-error}
BUILD=${BUILD:-build}
ESS=${ESSBENCH:-$BUILD/essbench}
DATA=${DATA_DIR:-out/bench-data}
BACKEND=${BACKEND:-omp}
SET=${SET:-nbody256}
SIZE=${SIZE:-512x512}
ERR_FRAMES=${ERR_FRAMES:-4}
STRUCT=${STRUCT:-grid}
STEPS=${STEPS:-0.25 0.5 1 2}
ERTS=${ERTS:-0.99 0.95}
REF_STEP=${REF_STEP:-0.25}
field=scripts/json-field.sh
export ESSBENCH_PLUGIN_PATH=${ESSBENCH_PLUGIN_PATH:-$BUILD}
if [ "$BACKEND" = cuda ]; then
    FILTERS=${FILTERS:-hw sw}
else
    FILTERS=sw
fi
WORK="$OUTDIR/work-error"
mkdir -p "$OUTDIR" "$WORK" "$DATA"
RESULTS="$OUTDIR/error-results.md"
threads=()
[ -n "${THREADS:-}" ] && threads=(--threads "$THREADS")

source bench/dataset.sh
set_info "$SET"

# render TAG ARGS...: ERR_FRAMES frames as WORK/TAG-<i>.exr, stats WORK/TAG.json.
render() {
    local tag=$1
    shift
    local cmd=("$ESS" run --volume "$vol" --tf "$tf" --size "$SIZE" --frames "$ERR_FRAMES"
               --image "$WORK/$tag-%d.exr" --stats "$WORK/$tag.json" "$@")
    echo "+ ${cmd[*]}"
    "${cmd[@]}"
}

render ref --backend omp ${threads[@]+"${threads[@]}"} --structure naive --step "$REF_STEP"
ref_ms=$($field "$WORK/ref.json" ms_mean)

table="| data set | backend | structure | filter | step | ERT | ms/frame | RMSE (mean) | PSNR dB (lowest) | max difference |
|---|---|---|---|---|---|---|---|---|---|"
# compare_field FILE KEY: a number of `essbench compare`'s one-line JSON
# object (scripts/json-field.sh reads one member per line).
compare_field() { sed -n "s/.*\"$2\": *\([^,}]*\).*/\1/p" "$1"; }

row_of() {  # tag filter step ert
    local tag=$1 sum=0 low="" mx=0 i js psnr
    for i in $(seq 0 $((ERR_FRAMES - 1))); do
        js="$WORK/$tag-cmp-$i.json"
        "$ESS" compare "$WORK/$tag-$i.exr" "$WORK/ref-$i.exr" >"$js"
        sum=$(awk -v a="$sum" -v b="$(compare_field "$js" rmse)" 'BEGIN { printf "%.9g", a + b }')
        psnr=$(compare_field "$js" psnr)
        [ "$psnr" = null ] && psnr=inf
        low=$(awk -v a="$low" -v b="$psnr" 'BEGIN { print (a == "" || (b != "inf" && (a == "inf" || b + 0 < a + 0))) ? b : a }')
        mx=$(awk -v a="$mx" -v b="$(compare_field "$js" max_abs)" 'BEGIN { print (b + 0 > a + 0) ? b : a }')
    done
    awk -v n="$name" -v be="$BACKEND" -v s="$STRUCT" -v f="$2" -v st="$3" -v e="$4" \
        -v ms="$($field "$WORK/$tag.json" ms_mean)" -v sum="$sum" -v k="$ERR_FRAMES" -v low="$low" -v mx="$mx" \
        'BEGIN { printf "| %s | %s | %s | %s | %s | %s | %.2f | %.3g | %s | %.4f |\n", n, be, s, f, st, e, ms, sum / k,
                 low == "inf" ? "identical" : sprintf("%.1f", low), mx }'
}

# variant TAG FILTER STEP ERT ARGS...: one row; a run that fails is a row too.
variant() {
    local tag=$1 f=$2 st=$3 e=$4
    shift 4
    if render "$tag" --backend "$BACKEND" ${threads[@]+"${threads[@]}"} ${fopt[@]+"${fopt[@]}"} \
        --structure "$STRUCT" "$@"; then
        table="$table
$(row_of "$tag" "$f" "$st" "$e")"
    else
        table="$table
| $name | $BACKEND | $STRUCT | $f | $st | $e | FAILED | - | - | - |"
    fi
}

for f in $FILTERS; do
    fopt=()
    [ "$BACKEND" = cuda ] && fopt=(--filter "$f")
    for st in $STEPS; do
        tag="$f-step$st"
        variant "$tag" "$f" "$st" off --step "$st"
    done
    for e in $ERTS; do
        tag="$f-ert$e"
        variant "$tag" "$f" 0.5 "$e" --step 0.5 --ert "$e"
    done
done

# The frames are large (16 bytes a pixel): only the stats and comparisons stay.
[ "${KEEP_IMAGES:-0}" = 1 ] || rm -f "$WORK"/*.exr
echo "$table"
cpu=$(sed -n 's/^model name[^:]*: //p' /proc/cpuinfo | head -1)
card=""
[ "$BACKEND" = cuda ] && card=", $(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | head -1 || echo "unknown GPU")"
{
    echo
    echo "### Image error against run time, $(date -u +%Y-%m-%d), $BACKEND backend, $cpu$card"
    echo
    echo "Command: \`BACKEND=$BACKEND SET=$SET SIZE=$SIZE ERR_FRAMES=$ERR_FRAMES STRUCT=$STRUCT bench/error.sh\`" \
         "(reference: \`essbench run --backend omp --structure naive --step $REF_STEP\`, $(printf %.1f "$ref_ms") ms/frame;" \
         "error over frames 0..$((ERR_FRAMES - 1)) of a $ERR_FRAMES-frame orbit, all four channels; ms/frame from the same runs)."
    echo
    echo "$table"
} >>"$RESULTS"
echo "appended to $RESULTS"

#!/usr/bin/env bash
# bench/gpu.sh [OUTDIR]: the CUDA backend's benchmark. A benchmark, not a
# test: nothing here passes or fails on a time.
#   (a) dense march (bench/dense_march.cu): every lattice sample of every ray
#       through a whole 512^3 / 1024^3 uint8 volume with the production
#       sampler: the hardware limit of the sample loop;
#   (b) `essbench run --backend cuda`, naive and grid, both filters, 1024x1024,
#       36 frames, on N-body 512^3 and 1024^3, Menger 729^3, shells 1024^3.
# Prints a markdown table and appends it (card, date, commands) to
# OUTDIR/gpu-results.md, for bench/RESULTS.md; per-run stats under OUTDIR/work.
#
# Data sets are ids of datasets.txt (file, TF and the `essbench gen` line;
# generated into DATA_DIR when missing).
# Environment: SETS (default "nbody512 nbody1k menger729 shells1024"),
# FILTERS ("hw sw"), STRUCTS ("naive grid"), FRAMES (36), SIZE (1024x1024),
# STEP (the run default, 0.5), CELL (the run default, 16), DENSE (1: run (a)),
# DENSE_SIZES ("512 1024"),
# TUNE (1: also A/B the renderer's knobs ESSBENCH_CUDA_BLOCK and
# ESSBENCH_CUDA_SMEM_TF on TUNE_SET, default the first set, 12 frames),
# DATA_DIR (out/bench-data).
set -euo pipefail
OUTDIR=${1:-out/bench-gpu}
BUILD=${BUILD:-build}
ESS=${ESSBENCH:-$BUILD/essbench}
DATA=${DATA_DIR:-out/bench-data}
SETS=${SETS:-nbody512 nbody1k menger729 shells1024}
FILTERS=${FILTERS:-hw sw}
STRUCTS=${STRUCTS:-naive grid}
FRAMES=${FRAMES:-36}
SIZE=${SIZE:-1024x1024}
DENSE=${DENSE:-1}
NVCC=${NVCC:-$(command -v nvcc || echo /usr/local/cuda/bin/nvcc)}
field=scripts/json-field.sh
export ESSBENCH_PLUGIN_PATH=${ESSBENCH_PLUGIN_PATH:-$BUILD}
WORK="$OUTDIR/work"   # per-run stats JSON, logs
mkdir -p "$OUTDIR" "$WORK" "$DATA"
RESULTS="$OUTDIR/gpu-results.md"
card=$(nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>/dev/null | head -1 || echo "unknown GPU")
extra=()
[ -n "${STEP:-}" ] && extra+=(--step "$STEP")
[ -n "${CELL:-}" ] && extra+=(--cell "$CELL")

# set ID: the data set's .raw path (generated if missing) and its TF, from
# datasets.txt, into the globals vol, tf, name.
set_info() {
    local line
    line=$(awk -v id="$1" '$1 == id' datasets.txt)
    [ -n "$line" ] || { echo "gpu.sh: no data set '$1' in datasets.txt" >&2; exit 1; }
    local file dims src
    file=$(echo "$line" | awk '{print $2}')
    dims=$(echo "$line" | awk '{print $3}')
    tf=$(echo "$line" | awk '{print $6}')
    src=$(echo "$line" | sed 's/.*gen=essbench gen //')
    vol="$DATA/$file"
    name="$1 ($dims)"
    if [ ! -f "$vol" ]; then
        case $line in
            *gen=essbench*) "$ESS" gen $src -o "$DATA" >/dev/null ;;
            *) echo "gpu.sh: $1 is a download: run scripts/fetch-datasets.sh first" >&2; exit 1 ;;
        esac
    fi
}

table="| data set | structure | filter | ms/frame | fps | samples/frame | Gsamples/s | classify ms | ranges ms | remap ms | fps vs naive |
|---|---|---|---|---|---|---|---|---|---|---|"
cmds=""
for set in $SETS; do
    set_info "$set"
    for f in $FILTERS; do
        naive_fps=
        for s in $STRUCTS; do
            js="$WORK/$set-$s-$f.json"
            cmd=("$ESS" run --backend cuda --filter "$f" --volume "$vol" --tf "$tf" --structure "$s"
                 --size "$SIZE" --frames "$FRAMES" ${extra[@]+"${extra[@]}"} --stats "$js")
            echo "+ ${cmd[*]}"
            "${cmd[@]}"
            cmds="$cmds
    ${cmd[*]}"
            ms=$($field "$js" ms_mean)
            fps=$($field "$js" fps_mean)
            spf=$($field "$js" samples_per_frame)
            cls=$($field "$js" classify_ms)
            rng=$(grep -m1 '"ranges":' "$js" | sed 's/.*: *//; s/,$//' || true)
            rmp=$(grep -m1 '"remap":' "$js" | sed 's/.*: *//; s/,$//' || true)
            [ "$s" = naive ] && naive_fps=$fps
            row=$(awk -v name="$name" -v s="$s" -v f="$f" -v ms="$ms" -v fps="$fps" -v spf="$spf" \
                -v cls="$cls" -v rng="${rng:-}" -v rmp="${rmp:-}" -v nf="${naive_fps:-}" 'BEGIN {
                    printf "| %s | %s | %s | %.2f | %.1f | %.3g | %.1f | %.3f | %s | %s | %s |", name, s, f, ms, fps, spf,
                        spf / (ms / 1000) / 1e9, cls, rng == "" ? "-" : sprintf("%.3f", rng),
                        rmp == "" ? "-" : sprintf("%.3f", rmp), nf == "" ? "-" : sprintf("%.2fx", fps / nf) }')
            table="$table
$row"
            echo "ROW $row"
        done
    done
done

dense_table=""
if [ "$DENSE" = 1 ]; then
    "$NVCC" -O3 -std=c++17 -Iinclude -gencode arch=compute_90,code=sm_90 bench/dense_march.cu \
        "$BUILD/obj/core/orbit.o" -o "$BUILD/dense_march"
    dense_table="| volume | filter | mode | Gsamples/s | ms/frame | samples/frame |
|---|---|---|---|---|---|"
    for n in ${DENSE_SIZES:-512 1024}; do
        for f in $FILTERS; do
            for mode in sample tf0 tf0s; do
                line=$("$BUILD/dense_march" "$n" "$SIZE" "$FRAMES" "$f" "${STEP:-0.5}" "$mode")
                echo "$line" | tee -a "$WORK/dense_march.log"
                row=$(echo "$line" | awk -v n="$n" -v f="$f" -v m="$mode" '{
                    for (i = 1; i <= NF; i++) { if ($i == "Gsamples/s,") g = $(i-1); if ($i == "ms/frame") ms = $(i-1); if ($i == "samples/frame") s = $(i-1) }
                    printf "| uint8 %s^3 (hash) | %s | %s | %s | %s | %s |", n, f, m, g, ms, s }')
                dense_table="$dense_table
$row"
            done
        done
    done
fi

tune_table=""
if [ "${TUNE:-0}" = 1 ]; then
    set1=${TUNE_SET:-${SETS%% *}}
    set_info "$set1"
    tvol=$vol ttf=$tf
    tune_table="| $set1 | structure | filter | block | smem TF | ms/frame |
|---|---|---|---|---|---|"
    for s in $STRUCTS; do
        for f in $FILTERS; do
            for blk in 128 256; do
                for stf in 0 1; do
                    js="$WORK/tune-$s-$f-$blk-$stf.json"
                    ESSBENCH_CUDA_BLOCK=$blk ESSBENCH_CUDA_SMEM_TF=$stf "$ESS" run --backend cuda --filter "$f" \
                        --volume "$tvol" --tf "$ttf" --structure "$s" --size "$SIZE" --frames 12 \
                        ${extra[@]+"${extra[@]}"} --stats "$js" >/dev/null
                    tune_table="$tune_table
| | $s | $f | $blk | $stf | $(printf %.3f "$($field "$js" ms_mean)") |"
                done
            done
        done
    done
fi

echo
[ -n "$dense_table" ] && { echo "$dense_table"; echo; }
[ -n "$tune_table" ] && { echo "$tune_table"; echo; }
echo "$table"
{
    echo
    echo "### GPU render, $(date -u +%Y-%m-%d), $card"
    echo
    echo "Command: \`bench/gpu.sh\` (SIZE=$SIZE FRAMES=$FRAMES${STEP:+ STEP=$STEP}${CELL:+ CELL=$CELL}; step and cell otherwise the \`essbench run\` defaults)."
    echo "Data sets: datasets.txt ids $SETS (generated by \`essbench gen\`), each with its TF from datasets.txt."
    if [ -n "$dense_table" ]; then
        echo
        echo "Dense march (\`build/dense_march N $SIZE $FRAMES FILTER ${STEP:-0.5} MODE\`, bench/dense_march.cu):"
        echo
        echo "$dense_table"
    fi
    if [ -n "$tune_table" ]; then
        echo
        echo "Renderer knobs (ESSBENCH_CUDA_BLOCK, ESSBENCH_CUDA_SMEM_TF), 12 frames:"
        echo
        echo "$tune_table"
    fi
    echo
    echo "$table"
    echo
    echo "Runs:"
    echo
    echo "$cmds"
} >>"$RESULTS"
echo "appended to $RESULTS"

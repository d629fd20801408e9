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
# Environment: SETS (default "nbody512 nbody1024 menger729 shells1024"),
# FILTERS ("hw sw"), STRUCTS ("naive grid"), FRAMES (36), SIZE (1024x1024),
# STEP (the run default, 0.5), CELL (the run default, 16), DENSE (1: run (a)),
# DATA_DIR (out/bench-data).
set -euo pipefail
OUTDIR=${1:-out/bench-gpu}
BUILD=${BUILD:-build}
ESS=${ESSBENCH:-$BUILD/essbench}
DATA=${DATA_DIR:-out/bench-data}
SETS=${SETS:-nbody512 nbody1024 menger729 shells1024}
FILTERS=${FILTERS:-hw sw}
STRUCTS=${STRUCTS:-naive grid}
FRAMES=${FRAMES:-36}
SIZE=${SIZE:-1024x1024}
DENSE=${DENSE:-1}
NVCC=${NVCC:-$(command -v nvcc || echo /usr/local/cuda/bin/nvcc)}
field=scripts/json-field.sh
export ESSBENCH_PLUGIN_PATH=${ESSBENCH_PLUGIN_PATH:-$BUILD}
WORK="$OUTDIR/work"   # per-run stats JSON, logs, fallback TFs
mkdir -p "$OUTDIR" "$WORK" "$DATA"
RESULTS="$OUTDIR/gpu-results.md"
card=$(nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>/dev/null | head -1 || echo "unknown GPU")
extra=()
[ -n "${STEP:-}" ] && extra+=(--step "$STEP")
[ -n "${CELL:-}" ] && extra+=(--cell "$CELL")

# Transfer functions: the repository's tf/ where present, else a fallback
# written here (named in the table's notes).
tf_for() {
    local name=$1 f="tf/$1.tf"
    if [ -f "$f" ]; then echo "$f"; return; fi
    f="$WORK/fallback-$name.tf"
    case $name in
        nbody) printf 'essbench-tf 1\n0 0 0 0 0\n24 0.1 0.2 0.8 0\n80 0.3 0.5 0.9 0.02\n160 1 0.6 0.2 0.15\n255 1 1 0.9 0.6\n' >"$f" ;;
        menger) printf 'essbench-tf 1\n0 0 0 0 0\n128 0.8 0.5 0.2 0\n255 0.9 0.8 0.6 0.3\n' >"$f" ;;
        shells) printf 'essbench-tf 1\n0 0 0 0 0\n40 0.2 0.4 1 0\n127 0.2 0.9 0.4 0.1\n191 1 0.8 0.2 0.2\n255 1 0.3 0.2 0.4\n' >"$f" ;;
    esac
    echo "$f"
}

dense_table=""
if [ "$DENSE" = 1 ]; then
    "$NVCC" -O3 -std=c++17 -Iinclude -gencode arch=compute_90,code=sm_90 bench/dense_march.cu \
        "$BUILD/obj/core/orbit.o" -o "$BUILD/dense_march"
    dense_table="| volume | filter | mode | Gsamples/s | ms/frame | samples/frame |
|---|---|---|---|---|---|"
    for n in 512 1024; do
        for f in $FILTERS; do
            for mode in sample tf0; do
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

gen() {   # gen KIND SIZE [extra args]: prints the .raw path
    local kind=$1 size=$2
    shift 2
    local raw="$DATA/${kind}_${size}x${size}x${size}_uint8.raw"
    [ -f "$raw" ] || "$ESS" gen "$kind" -o "$DATA" --size "$size" "$@" >/dev/null
    echo "$raw"
}

table="| data set | structure | filter | ms/frame | fps | samples/frame | Gsamples/s | classify ms | ranges ms | remap ms | fps vs naive |
|---|---|---|---|---|---|---|---|---|---|---|"
cmds=""
for set in $SETS; do
    case $set in
        nbody512) vol=$(gen nbody 512); tf=$(tf_for nbody); name="N-body 512^3" ;;
        nbody1024) vol=$(gen nbody 1024); tf=$(tf_for nbody); name="N-body 1024^3" ;;
        menger729) vol=$(gen menger 729 --level 6); tf=$(tf_for menger); name="Menger 729^3" ;;
        shells1024) vol=$(gen shells 1024); tf=$(tf_for shells); name="shells 1024^3" ;;
        *) echo "gpu.sh: unknown set $set" >&2; exit 1 ;;
    esac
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
        done
    done
done

echo
[ -n "$dense_table" ] && { echo "$dense_table"; echo; }
echo "$table"
{
    echo
    echo "### GPU render, $(date -u +%Y-%m-%d), $card"
    echo
    echo "Command: \`bench/gpu.sh\` (SIZE=$SIZE FRAMES=$FRAMES${STEP:+ STEP=$STEP}${CELL:+ CELL=$CELL}; step and cell otherwise the \`essbench run\` defaults)."
    echo "Volumes from \`essbench gen\` (menger --level 6); TFs: $(for t in nbody menger shells; do printf '%s ' "$(tf_for $t)"; done)"
    if [ -n "$dense_table" ]; then
        echo
        echo "Dense march (\`build/dense_march N $SIZE $FRAMES FILTER ${STEP:-0.5} MODE\`, bench/dense_march.cu):"
        echo
        echo "$dense_table"
    fi
    echo
    echo "$table"
    echo
    echo "Runs:"
    echo
    echo "$cmds"
} >>"$RESULTS"
echo "appended to $RESULTS"

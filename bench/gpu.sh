#!/usr/bin/env bash
# bench/gpu.sh [OUTDIR]: the CUDA backend's benchmark. A benchmark, not a
# test: nothing here passes or fails on a time.
#   (a) dense march (bench/dense_march.cu): every lattice sample of every ray
#       through a whole 512^3 / 1024^3 uint8 volume with the production
#       sampler: the hardware limit of the sample loop;
#   (b) `essbench run --backend cuda`, every structure (naive, grid, the k-d
#       trees, LBVH, hybrid), 1024x1024, 36 frames, on N-body 512^3 and
#       1024^3, Menger 729^3, shells 1024^3: the hardware filter for all, the
#       software filter for SW_STRUCTS. k-d trees and hybrids are built on the
#       CPU (--build-backend omp, the paper's "CPU" columns: the CUDA backend
#       has no builder for them), the rest on the GPU;
#   (c) the LBVH build on the GPU (device phases, CUDA events) on N-body
#       256^3..2048^3 and Menger 729^3, the best of LBVH_REPS runs;
#   (d) k-d trees built on the GPU (--builder parallel and binned): build
#       ms, nodes, height and fps of the tree, beside the LBVH's build;
#   (e) image error against run time (bench/error.sh): filter, step, ERT.
# Prints markdown tables and appends them (card, date, commands) to
# OUTDIR/gpu-results.md, for bench/RESULTS.md; per-run stats under OUTDIR/work.
#
# Data sets are ids of datasets.txt (file, TF and the `essbench gen` line;
# generated into DATA_DIR when missing).
# Environment: SETS (default "nbody512 nbody1k menger729 shells1024"),
# FILTERS ("hw sw"), STRUCTS ("naive grid kd-shallow kd-mls32 kd-mls128 lbvh
# hybrid"), SW_STRUCTS (the structures also run with the sw filter, "naive
# grid"; "all" for every one), FRAMES (36), SIZE (1024x1024), STEP (the run
# default, 0.5), CELL (the run default, 16), DENSE (1: run (a)),
# DENSE_SIZES ("512 1024"), LBVH_SETS ("nbody256 nbody512 nbody1k nbody2k
# menger729"; empty: skip (c); nbody2k is an 8 GiB file), LBVH_REPS (3),
# KD_SETS (k-d trees built on the GPU, "nbody256 nbody512 nbody1k
# menger729"; empty: skip (d)), KD_BUILDERS ("parallel binned"),
# KD_BINNED_SETS (where the slow binned builder runs, "nbody256 nbody512"),
# KD_STRUCTS ("kd-shallow kd-mls32 kd-mls128"), KD_REPS (3), KD_FRAMES (12),
# ERR (1: (e), bench/error.sh with BACKEND=cuda on ERR_SET, default the first
# set, at ERR_SIZE, default 512x512), TUNE (1: also A/B the renderer's knobs ESSBENCH_CUDA_BLOCK,
# ESSBENCH_CUDA_SMEM_TF and ESSBENCH_CUDA_TREE over TUNE_BLOCKS (default "128 256"), TUNE_SMEM ("0 1")
# and TUNE_TREES ("warp") on TUNE_SET, default the first set, 12 frames, for TUNE_STRUCTS, default
# "naive grid"), DATA_DIR (out/bench-data).
set -euo pipefail
OUTDIR=${1:-out/bench-gpu}
BUILD=${BUILD:-build}
ESS=${ESSBENCH:-$BUILD/essbench}
DATA=${DATA_DIR:-out/bench-data}
SETS=${SETS:-nbody512 nbody1k menger729 shells1024}
FILTERS=${FILTERS:-hw sw}
STRUCTS=${STRUCTS:-naive grid kd-shallow kd-mls32 kd-mls128 lbvh hybrid}
SW_STRUCTS=${SW_STRUCTS:-naive grid}
LBVH_SETS=${LBVH_SETS-nbody256 nbody512 nbody1k nbody2k menger729}
LBVH_REPS=${LBVH_REPS:-3}
KD_SETS=${KD_SETS-nbody256 nbody512 nbody1k menger729}
KD_BUILDERS=${KD_BUILDERS:-parallel binned}
KD_BINNED_SETS=${KD_BINNED_SETS:-nbody256 nbody512}
KD_STRUCTS=${KD_STRUCTS:-kd-shallow kd-mls32 kd-mls128}
KD_REPS=${KD_REPS:-3}
KD_FRAMES=${KD_FRAMES:-12}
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

source bench/dataset.sh
source bench/stats.sh

# Where a structure is built: k-d trees and hybrids on the CPU.
build_backend() {
    case $1 in
        kd*|hybrid*) echo omp ;;
        *) echo cuda ;;
    esac
}

in_list() {
    local x
    [ "$2" = all ] && return 0
    for x in $2; do [ "$x" = "$1" ] && return 0; done
    return 1
}

# (a) first: it is short, and every other figure is stated against it.
dense_table=""
if [ "$DENSE" = 1 ] && ! "$NVCC" -O3 -std=c++17 -Iinclude -gencode arch=compute_90,code=sm_90 \
        bench/dense_march.cu "$BUILD/obj/core/orbit.o" -o "$BUILD/dense_march"; then
    echo "DENSE gpu.sh: bench/dense_march.cu did not build; (a) skipped"
    DENSE=0
fi
if [ "$DENSE" = 1 ]; then
    dense_table="| volume | filter | mode | Gsamples/s | ms/frame | samples/frame |
|---|---|---|---|---|---|"
    for n in ${DENSE_SIZES:-512 1024}; do
        for f in $FILTERS; do
            for mode in sample tf0 tf0s; do
                line=$("$BUILD/dense_march" "$n" "$SIZE" "$FRAMES" "$f" "${STEP:-0.5}" "$mode") || line="FAILED"
                echo "DENSE $line" | tee -a "$WORK/dense_march.log"
                row=$(echo "$line" | awk -v n="$n" -v f="$f" -v m="$mode" '{
                    for (i = 1; i <= NF; i++) { if ($i == "Gsamples/s,") g = $(i-1); if ($i == "ms/frame") ms = $(i-1); if ($i == "samples/frame") s = $(i-1) }
                    printf "| uint8 %s^3 (hash) | %s | %s | %s | %s | %s |", n, f, m, g, ms, s }')
                dense_table="$dense_table
$row"
            done
        done
    done
fi

table="| data set | structure | built on | filter | ms/frame | fps | samples/frame | Gsamples/s | classify ms | build ms | build phases (ms) | nodes / cells | fps vs naive |
|---|---|---|---|---|---|---|---|---|---|---|---|---|"
cmds=""
for set in $SETS; do
    set_info "$set"
    for f in $FILTERS; do
        naive_fps=
        for s in $STRUCTS; do
            [ "$f" = sw ] && ! in_list "$s" "$SW_STRUCTS" && continue
            js="$WORK/$set-$s-$f.json"
            bb=$(build_backend "$s")
            bopt=()
            [ "$bb" = omp ] && bopt=(--build-backend omp)
            cmd=("$ESS" run --backend cuda ${bopt[@]+"${bopt[@]}"} --filter "$f" --volume "$vol" --tf "$tf"
                 --structure "$s" --size "$SIZE" --frames "$FRAMES" ${extra[@]+"${extra[@]}"} --stats "$js")
            echo "+ ${cmd[*]}"
            cmds="$cmds
    ${cmd[*]}"
            # A failed run is a row of the table, not the end of the benchmark.
            if ! "${cmd[@]}"; then
                row="| $name | $s | $bb | $f | FAILED (bench.log) | - | - | - | - | - | - | - | - |"
                table="$table
$row"
                echo "ROW $row"
                continue
            fi
            ms=$($field "$js" ms_mean)
            fps=$($field "$js" fps_mean)
            spf=$($field "$js" samples_per_frame)
            cls=$($field "$js" classify_ms)
            bms=$($field "$js" total_ms)
            phs=$(phases_of "$js")
            nodes=$($field "$js" nodes 2>/dev/null || true)
            [ -z "$nodes" ] && nodes=$($field "$js" cells 2>/dev/null || true)
            [ "$s" = naive ] && naive_fps=$fps
            row=$(awk -v name="$name" -v s="$s" -v bb="$bb" -v f="$f" -v ms="$ms" -v fps="$fps" -v spf="$spf" \
                -v cls="$cls" -v bms="$bms" -v phs="${phs:--}" -v nodes="${nodes:--}" -v nf="${naive_fps:-}" 'BEGIN {
                    printf "| %s | %s | %s | %s | %.2f | %.1f | %.3g | %.1f | %.3f | %.2f | %s | %s | %s |", name, s, bb, f,
                        ms, fps, spf, spf / (ms / 1000) / 1e9, cls, bms, phs, nodes,
                        nf == "" ? "-" : sprintf("%.2fx", fps / nf) }')
            table="$table
$row"
            echo "ROW $row"
        done
    done
done

# (e) Image error against run time (bench/error.sh): filter hw/sw, step and
# ERT on the GPU against the CPU's naive render at step 0.25. Its table goes
# to OUTDIR/error-results.md, beside gpu-results.md.
if [ "${ERR:-1}" = 1 ]; then
    BACKEND=cuda SET=${ERR_SET:-${SETS%% *}} SIZE=${ERR_SIZE:-512x512} BUILD=$BUILD DATA_DIR=$DATA \
        bench/error.sh "$OUTDIR" | sed 's/^|/ERR |/' || echo "ERR bench/error.sh failed (bench.log)"
fi

# (c) The LBVH build on the GPU. Device ms: the sum of the event-timed
# phases (classify .. layout), the best of LBVH_REPS runs; download (the
# node array to the host) and the build's wall time are shown beside it.
# CUDA_MODULE_LOADING=EAGER loads every kernel at context creation, so no
# phase waits for a module to load on its first launch.
lbvh_table=""
lbvh_cmds=""
if [ -n "$LBVH_SETS" ]; then
    lbvh_table="| data set | leaves (non-empty 8^3 bricks) | nodes | height | device ms | classify | compact | morton | sort | hierarchy | boxes | layout | download ms | build wall ms |
|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    for set in $LBVH_SETS; do
        set_info "$set"
        best=""
        for r in $(seq 1 "$LBVH_REPS"); do
            js="$WORK/lbvh-$set-$r.json"
            cmd=("$ESS" run --backend cuda --volume "$vol" --tf "$tf" --structure lbvh --size 64x64 --frames 1
                 --stats "$js")
            echo "+ CUDA_MODULE_LOADING=EAGER ${cmd[*]}"
            if ! CUDA_MODULE_LOADING=EAGER "${cmd[@]}"; then
                best=failed
                break
            fi
            [ "$r" = 1 ] && lbvh_cmds="$lbvh_cmds
    CUDA_MODULE_LOADING=EAGER ${cmd[*]}"
            dev=0
            for p in classify compact morton sort hierarchy boxes layout; do
                v=$(phase_of "$js" "$p")
                dev=$(awk -v a="$dev" -v b="${v:-0}" 'BEGIN { printf "%.6f", a + b }')
            done
            if [ -z "$best" ] || awk -v a="$dev" -v b="$bestdev" 'BEGIN { exit !(a < b) }'; then
                best=$js
                bestdev=$dev
            fi
        done
        if [ "$best" = failed ]; then
            lbvh_table="$lbvh_table
| $name | FAILED (bench.log) | - | - | - | - | - | - | - | - | - | - | - | - |"
            echo "LBVH $name FAILED"
            continue
        fi
        row="| $name | $($field "$best" leaves) | $($field "$best" nodes) | $($field "$best" height) | $(printf %.3f "$bestdev")"
        for p in classify compact morton sort hierarchy boxes layout download; do
            v=$(phase_of "$best" "$p")
            row="$row | $( [ -n "$v" ] && printf %.3f "$v" || echo -)"
        done
        row="$row | $(printf %.2f "$($field "$best" total_ms)") |"
        lbvh_table="$lbvh_table
$row"
        echo "LBVH $row"
    done
fi

# (d) k-d trees built on the GPU (issue 6): build ms of each GPU builder
# (the best of KD_REPS runs; device ms = the event-timed phases, wall = the
# build's total_ms) and the fps of the tree it built, beside the LBVH's
# device ms from (c) where that ran on the same set.
kd_table=""
kd_cmds=""
if [ -n "$KD_SETS" ]; then
    kd_table="| data set | structure | builder | bins | nodes | height | device ms | build phases (ms) | build wall ms | fps | vs LBVH build |
|---|---|---|---|---|---|---|---|---|---|---|"
    for set in $KD_SETS; do
        set_info "$set"
        lbvh_ms=$(echo "$lbvh_table" | awk -F'|' -v n="$name" '$2 == " " n " " { gsub(/ /, "", $6); print $6 }')
        for b in $KD_BUILDERS; do
            [ "$b" = binned ] && ! in_list "$set" "$KD_BINNED_SETS" && continue
            for s in $KD_STRUCTS; do
                best=""
                for r in $(seq 1 "$KD_REPS"); do
                    js="$WORK/kd-$set-$s-$b-$r.json"
                    frames=1
                    [ "$r" = 1 ] && frames=$KD_FRAMES
                    cmd=("$ESS" run --backend cuda --builder "$b" --volume "$vol" --tf "$tf" --structure "$s"
                         --size "$SIZE" --frames "$frames" ${extra[@]+"${extra[@]}"} --stats "$js")
                    echo "+ CUDA_MODULE_LOADING=EAGER ${cmd[*]}"
                    if ! CUDA_MODULE_LOADING=EAGER "${cmd[@]}"; then
                        best=failed
                        break
                    fi
                    [ "$r" = 1 ] && { kd_cmds="$kd_cmds
    CUDA_MODULE_LOADING=EAGER ${cmd[*]}"; fps=$($field "$js" fps_mean); }
                    dev=0
                    # (tasks and order: the parallel builder's deep trees of
                    # at most 65536 cells, kd_parallel.cu)
                    for p in classify cells split tasks order; do
                        v=$(phase_of "$js" "$p")
                        dev=$(awk -v a="$dev" -v b="${v:-0}" 'BEGIN { printf "%.6f", a + b }')
                    done
                    if [ -z "$best" ] || awk -v a="$dev" -v b="$bestdev" 'BEGIN { exit !(a < b) }'; then
                        best=$js
                        bestdev=$dev
                    fi
                done
                if [ "$best" = failed ]; then
                    kd_table="$kd_table
| $name | $s | $b | - | - | - | FAILED (bench.log) | - | - | - | - |"
                    continue
                fi
                vs=-
                [ -n "$lbvh_ms" ] && vs=$(awk -v a="$bestdev" -v b="$lbvh_ms" 'BEGIN { printf "%.2fx", a / b }')
                row="| $name | $s | $b | $($field "$best" bins) | $($field "$best" nodes) | $($field "$best" height) | $(printf %.3f "$bestdev") | $(phases_of "$best") | $(printf %.2f "$($field "$best" total_ms)") | $(printf %.1f "$fps") | $vs |"
                kd_table="$kd_table
$row"
                echo "KD $row"
            done
        done
    done
fi

tune_table=""
if [ "${TUNE:-0}" = 1 ]; then
    set1=${TUNE_SET:-${SETS%% *}}
    set_info "$set1"
    tvol=$vol ttf=$tf
    tune_table="| $set1 | structure | filter | block | smem TF | tree walk | ms/frame | samples/frame |
|---|---|---|---|---|---|---|---|"
    for s in ${TUNE_STRUCTS:-naive grid}; do
        tbopt=()
        [ "$(build_backend "$s")" = omp ] && tbopt=(--build-backend omp)
        for f in $FILTERS; do
            for blk in ${TUNE_BLOCKS:-128 256}; do
                for stf in ${TUNE_SMEM:-0 1}; do
                    for tw in ${TUNE_TREES:-warp}; do
                        js="$WORK/tune-$s-$f-$blk-$stf-$tw.json"
                        if ESSBENCH_CUDA_BLOCK=$blk ESSBENCH_CUDA_SMEM_TF=$stf ESSBENCH_CUDA_TREE=$tw \
                            "$ESS" run --backend cuda ${tbopt[@]+"${tbopt[@]}"} --filter "$f" \
                            --volume "$tvol" --tf "$ttf" --structure "$s" --size "$SIZE" --frames 12 \
                            ${extra[@]+"${extra[@]}"} --stats "$js"; then
                            ms=$(printf %.3f "$($field "$js" ms_mean)")
                            row="| | $s | $f | $blk | $stf | $tw | $ms | $($field "$js" samples_per_frame) |"
                        else
                            row="| | $s | $f | $blk | $stf | $tw | FAILED (bench.log) | |"
                        fi
                        echo "TUNE $row"
                        tune_table="$tune_table
$row"
                    done
                done
            done
        done
    done
fi

echo
[ -n "$dense_table" ] && { echo "$dense_table"; echo; }
[ -n "$tune_table" ] && { echo "$tune_table"; echo; }
echo "$table"
[ -n "$lbvh_table" ] && { echo; echo "$lbvh_table"; }
[ -n "$kd_table" ] && { echo; echo "$kd_table"; }
{
    echo
    echo "### GPU render, $(date -u +%Y-%m-%d), $card"
    echo
    echo "Command: \`bench/gpu.sh\` (SIZE=$SIZE FRAMES=$FRAMES${STEP:+ STEP=$STEP}${CELL:+ CELL=$CELL}; step and cell otherwise the \`essbench run\` defaults)."
    echo "Data sets: datasets.txt ids $SETS (generated by \`essbench gen\`), each with its TF from datasets.txt."
    echo "k-d trees and hybrids built on the CPU of the same machine (\`--build-backend omp\`, all cores), the rest on the GPU; build ms = the build's total_ms (for CPU builds including the upload to the GPU); sw filter only for: $SW_STRUCTS."
    if [ -n "$dense_table" ]; then
        echo
        echo "Dense march (\`build/dense_march N $SIZE $FRAMES FILTER ${STEP:-0.5} MODE\`, bench/dense_march.cu):"
        echo
        echo "$dense_table"
    fi
    if [ -n "$tune_table" ]; then
        echo
        echo "Renderer knobs (ESSBENCH_CUDA_BLOCK, ESSBENCH_CUDA_SMEM_TF, ESSBENCH_CUDA_TREE), 12 frames:"
        echo
        echo "$tune_table"
    fi
    echo
    echo "$table"
    if [ -n "$lbvh_table" ]; then
        echo
        echo "LBVH build on the GPU (brick 8; device ms = the event-timed phases classify..layout, best of $LBVH_REPS runs; download = the node array to the host; wall = the build's total_ms). Targets (issue 5, H100): N-body 1024^3 <= 3 ms, 2048^3 <= 20 ms; the paper: 16 ms for 2048^3 on a Titan V."
        echo
        echo "$lbvh_table"
    fi
    if [ -n "$kd_table" ]; then
        echo
        echo "k-d trees built on the GPU (issue 6; device ms = the event-timed phases classify, cells, split, tasks, order, best of $KD_REPS runs; wall = the build's total_ms; fps over $KD_FRAMES frames at $SIZE; vs LBVH = device ms over the LBVH's from the table above). Targets (H100): kd-mls32 of N-body 1024^3 <= 20 ms, kd-shallow <= 5 ms, deep trees within 3x of the LBVH build; the paper (Titan V, 4 bins): 3.6 s for kd-mls32 on N-body 1K."
        echo
        echo "$kd_table"
    fi
    echo
    echo "Runs:"
    echo
    echo "$cmds"
    [ -n "$lbvh_cmds" ] && echo "$lbvh_cmds"
    [ -n "$kd_cmds" ] && echo "$kd_cmds"
} >>"$RESULTS"
echo "appended to $RESULTS"

#!/usr/bin/env bash
# bench/kd-cpu.sh: CPU (OpenMP) build times of kd-shallow, kd-mls32 and
# kd-mls128 on N-body 256^3, 512^3, 1024^3 and Menger 729^3, with nodes and
# height, beside the paper's figures (8-core Xeon Gold 5122; Tables 1 and 2
# of Zellmann's comparison). Only the build matters: one 64x64 frame each.
# Where a CUDA device is available (or GPU=1), it also renders each variant
# built on the CPU on the GPU (--build-backend omp --backend cuda, 1024x1024,
# 36 frames) beside naive and grid on the same data.
#
# Appends the tables to bench/RESULTS.md with the CPU, the date and the
# commands. A benchmark, not a test: nothing here passes or fails.
#   THREADS=N (default: all cores)  DATA_DIR (default /tmp/essbench-data: the
#   1024^3 volume is 1 GiB, keep it out of the repository)  GPU=0|1|auto
set -euo pipefail
BUILD=${BUILD:-build}
ESS=${ESSBENCH:-$BUILD/essbench}
DATA=${DATA_DIR:-/tmp/essbench-data}
OUT=${BENCH_OUT:-/tmp/essbench-bench-kd}
RESULTS=${RESULTS:-bench/RESULTS.md}
GPU=${GPU:-auto}
field=scripts/json-field.sh
threads=${THREADS:-$(nproc)}
mkdir -p "$DATA" "$OUT"

# The paper's figures, copied from paper-table1.csv (nodes, height) and
# paper-table2.csv (build seconds, CPU builder on 8 cores), rows
# "N-Body 256", "N-Body 512", "N-Body 1K" and "Sponge"/"Menger Sponge".
paper() { # scene structure -> "build_s nodes height"
    case "$1/$2" in
        nbody256/kd-shallow) echo "0.004 21 8" ;;
        nbody256/kd-mls32) echo "0.069 2917 26" ;;
        nbody256/kd-mls128) echo "0.059 2095 24" ;;
        nbody512/kd-shallow) echo "0.133 21 8" ;;
        nbody512/kd-mls32) echo "0.331 13427 34" ;;
        nbody512/kd-mls128) echo "0.276 9367 34" ;;
        nbody1024/kd-shallow) echo "1.426 25 10" ;;
        nbody1024/kd-mls32) echo "2.627 39287 59" ;;
        nbody1024/kd-mls128) echo "2.279 28991 53" ;;
        menger729/kd-shallow) echo "1.116 1 1" ;;
        menger729/kd-mls32) echo "8.48 115335 22" ;;
        menger729/kd-mls128) echo "3.713 1399 13" ;;
    esac
}

volume_of() {
    case $1 in
        nbody*) n=${1#nbody}; f="$DATA/nbody_${n}x${n}x${n}_uint8.raw"
            [ -f "$f" ] || "$ESS" gen nbody -o "$DATA" --size "$n" --seed 1 >/dev/null ;;
        menger729) f="$DATA/menger_729x729x729_uint8.raw"
            [ -f "$f" ] || "$ESS" gen menger -o "$DATA" --size 729 --level 6 >/dev/null ;;
    esac
    echo "$f"
}
tf_of() { case $1 in nbody*) echo tf/nbody.tf ;; menger*) echo tf/menger.tf ;; esac; }
name_of() { case $1 in nbody*) echo "N-body ${1#nbody}^3" ;; menger729) echo "Menger 729^3" ;; esac; }

cpu=$(sed -n 's/^model name[^:]*: //p' /proc/cpuinfo | head -1)
scenes="nbody256 nbody512 nbody1024 menger729"
variants="kd-shallow kd-mls32 kd-mls128"
builders=${BUILDERS:-sweep binned parallel}
table="| data set | structure | builder | build ms | classify / svt or cells / split ms | nodes | height | paper build ms (8 cores) | paper nodes | paper height | build vs paper |
|---|---|---|---|---|---|---|---|---|---|---|"
for scene in $scenes; do
    vol=$(volume_of "$scene")
    tf=$(tf_of "$scene")
    for s in $variants; do
        for b in $builders; do
            js="$OUT/$scene-$s-$b.json"
            "$ESS" run --backend omp --threads "$threads" --builder "$b" --volume "$vol" --tf "$tf" --structure "$s" \
                --frames 1 --size 64x64 --stats "$js" >/dev/null
            read -r pb pn ph <<<"$(paper "$scene" "$s")"
            # the sweep's middle phase is svt (the tables), the raster builders' cells
            mid=$($field "$js" svt 2>/dev/null || $field "$js" cells)
            row=$(awk -v name="$(name_of "$scene")" -v s="$s" -v b="$b" -v ms="$($field "$js" total_ms)" \
                -v c="$($field "$js" classify)" -v v="$mid" -v p="$($field "$js" split)" \
                -v n="$($field "$js" nodes)" -v h="$($field "$js" height)" -v pb="$pb" -v pn="$pn" -v ph="$ph" \
                'BEGIN { printf "| %s | %s | %s | %.1f | %.1f / %.1f / %.1f | %d | %d | %.0f | %d | %d | %.2fx |", name, s, b, ms, c, v, p, n, h, pb * 1000, pn, ph, pb * 1000 / ms }')
            echo "$row"
            table="$table
$row"
        done
    done
done

gpu_table=
if [ "$GPU" = auto ]; then
    if "$ESS" backends 2>/dev/null | grep -q '^cuda: available'; then GPU=1; else GPU=0; fi
fi
if [ "$GPU" = 1 ]; then
    card=$("$ESS" backends 2>/dev/null | sed -n 's/^cuda: available: //p' | sed 's/ (.*$//' | head -1)
    gpu_table="| data set | structure | build | fps (mean) | ms/frame | samples/frame |
|---|---|---|---|---|---|"
    for scene in nbody512 nbody1024 menger729; do
        vol=$(volume_of "$scene")
        tf=$(tf_of "$scene")
        for s in naive grid $variants; do
            js="$OUT/gpu-$scene-$s.json"
            case $s in kd-*) bb="--build-backend omp"; how="omp" ;; *) bb=""; how="cuda" ;; esac
            # shellcheck disable=SC2086
            if "$ESS" run --backend cuda $bb --volume "$vol" --tf "$tf" --structure "$s" --size 1024x1024 \
                --frames 36 --stats "$js" >/dev/null 2>"$OUT/gpu-$scene-$s.err"; then
                row=$(awk -v name="$(name_of "$scene")" -v s="$s" -v how="$how" -v fps="$($field "$js" fps_mean)" \
                    -v ms="$($field "$js" ms_mean)" -v spf="$($field "$js" samples_per_frame)" \
                    'BEGIN { printf "| %s | %s | %s | %.1f | %.3f | %.0f |", name, s, how, fps, ms, spf }')
            else
                row="| $(name_of "$scene") | $s | $how | failed: $(head -c 120 "$OUT/gpu-$scene-$s.err" | tr '\n|' '  ') | | |"
            fi
            echo "$row"
            gpu_table="$gpu_table
$row"
        done
    done
fi

{
    echo
    echo "### k-d tree CPU build, $(date -u +%Y-%m-%d), $cpu, $threads threads"
    echo
    echo "Command: \`bench/kd-cpu.sh\` (BUILDERS=\"$builders\"; per row: \`essbench run --backend omp --threads $threads --builder B --structure S"
    echo "--frames 1 --size 64x64 --stats F\` on \`essbench gen nbody --size N --seed 1\` with tf/nbody.tf and"
    echo "\`essbench gen menger --size 729 --level 6\` with tf/menger.tf). Build ms = the build's total_ms: classify"
    echo "(the occupancy of the 27-neighbourhood rule, per 32^3 brick), svt (the bricks' summed volume tables, sweep"
    echo "builder) or cells (the 8^3 macro cells' tight boxes, binned and parallel builders, 4 bins) and split (the"
    echo "top-down recursion, or the levels of the parallel builder). Paper: 8-core Xeon Gold 5122, its own N-body data and per-voxel occupancy"
    echo "(no halo), so node counts are comparable in kind only."
    echo
    echo "$table"
    if [ -n "$gpu_table" ]; then
        echo
        echo "GPU render on $card, 1024x1024, 36-frame orbit; k-d trees built on the CPU"
        echo "(\`essbench run --backend cuda --build-backend omp --size 1024x1024 --frames 36\`):"
        echo
        echo "$gpu_table"
    fi
} >>"$RESULTS"
echo "appended to $RESULTS"

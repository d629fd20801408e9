#!/usr/bin/env bash
# make bench-cpu: naive and grid on N-body 256^3 and Menger 243^3 at 512x512,
# 8 frames, on all cores. Appends a table to bench/RESULTS.md with the CPU,
# date and command. A benchmark, not a test: nothing here passes or fails.
set -euo pipefail
BUILD=${BUILD:-build}
ESS=${ESSBENCH:-$BUILD/essbench}
DATA=${DATA_DIR:-out/bench-data}
OUT=${BENCH_OUT:-out/bench-cpu}
RESULTS=${RESULTS:-bench/RESULTS.md}
field=scripts/json-field.sh
threads=${THREADS:-$(nproc)}
mkdir -p "$DATA" "$OUT"
[ -f "$DATA/nbody_256x256x256_uint8.raw" ] || "$ESS" gen nbody -o "$DATA" --size 256 --seed 1 >/dev/null
[ -f "$DATA/menger_243x243x243_uint8.raw" ] || "$ESS" gen menger -o "$DATA" --size 243 --level 5 >/dev/null
cpu=$(sed -n 's/^model name[^:]*: //p' /proc/cpuinfo | head -1)
table="| data set | structure | ms/frame (mean) | fps | samples/frame | samples/s per core | speedup vs naive |
|---|---|---|---|---|---|---|"
for scene in nbody menger; do
    case $scene in
        nbody) vol="$DATA/nbody_256x256x256_uint8.raw"; tf=tf/nbody.tf; name="N-body 256^3" ;;
        menger) vol="$DATA/menger_243x243x243_uint8.raw"; tf=tf/menger.tf; name="Menger 243^3" ;;
    esac
    naive_ms=
    for s in naive grid; do
        "$ESS" run --backend omp --threads "$threads" --volume "$vol" --tf "$tf" --structure "$s" \
            --size 512x512 --frames 8 --stats "$OUT/$scene-$s.json"
        ms=$($field "$OUT/$scene-$s.json" ms_mean)
        spf=$($field "$OUT/$scene-$s.json" samples_per_frame)
        fps=$($field "$OUT/$scene-$s.json" fps_mean)
        [ -n "$naive_ms" ] || naive_ms=$ms
        row=$(awk -v ms="$ms" -v spf="$spf" -v fps="$fps" -v t="$threads" -v n="$naive_ms" \
            -v name="$name" -v s="$s" 'BEGIN { printf "| %s | %s | %.1f | %.2f | %.0f | %.1f M | %.2fx |", name, s, ms, fps, spf, spf / (ms / 1000) / t / 1e6, n / ms }')
        table="$table
$row"
    done
done
echo "$table"
{
    echo
    echo "### CPU render, $(date -u +%Y-%m-%d), $cpu, $threads threads"
    echo
    echo "Command: \`make bench-cpu\` (bench/cpu.sh: \`essbench run --backend omp --threads $threads --size 512x512 --frames 8\`)"
    echo
    echo "$table"
} >>"$RESULTS"
echo "appended to $RESULTS"

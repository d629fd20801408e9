#!/usr/bin/env bash
# bench/kd-profile.sh OUTDIR: where one parallel k-d build's split goes on a
# GPU (not a benchmark: ncu serializes and replays the kernels). Per data
# set of KP_SETS (default "nbody256 menger729") and structure of KP_STRUCTS
# (default kd-mls32): the split ms of KP_REPS (2) plain runs, then the
# build under ncu with warm caches and the clocks as they are
# (--cache-control none --clock-control none), summed per kernel name: a
# `KPROF set struct kernel launches=N sum_us=S max_us=M` line each and a
# `KPROF set struct all sum_us=S` line, so that the split (events around
# the levels) can be set beside its kernels' own time. KP_DETAIL=REGEX
# also profiles the kernels matching REGEX (e.g. 'kp_reduce|kp_choose') in
# one more build with ncu's stall, throughput, memory and source sections,
# into detail-SET-STRUCT.txt (every launch's details) and, where this ncu
# can print it, detail-SET-STRUCT-sass.csv (the SASS with its stall
# samples; build with NVCC="nvcc -lineinfo" to see the source lines too).
# Expects build/ made and ESSBENCH_CUDA_* knobs pass through.
set -uo pipefail
OUT=${1:?usage: bench/kd-profile.sh OUTDIR}
ESS=build/essbench
DATA=${DATA_DIR:-out/bench-data}
NCU=${NCU:-$(command -v ncu || ls /usr/local/cuda/bin/ncu 2>/dev/null || echo ncu)}
export ESSBENCH_PLUGIN_PATH=build
mkdir -p "$OUT" "$DATA"
. bench/dataset.sh
. bench/stats.sh
for s in ${KP_SETS:-nbody256 menger729}; do
    set_info "$s"
    for st in ${KP_STRUCTS:-kd-mls32}; do
        for r in $(seq 1 "${KP_REPS:-2}"); do
            js=$OUT/plain-$s-$st-$r.json
            "$ESS" run --backend cuda --volume "$vol" --tf "$tf" --structure "$st" --size 64x64 --frames 1 \
                --stats "$js" >/dev/null 2>&1 && echo "KPROF $s $st plain split_ms=$(phase_of "$js" split)"
        done
        csv=$OUT/ncu-$s-$st.csv
        "$NCU" --clock-control none --cache-control none --metrics gpu__time_duration.sum --csv \
            "$ESS" run --backend cuda --volume "$vol" --tf "$tf" --structure "$st" --size 64x64 --frames 1 \
            >"$csv" 2>"$OUT/ncu-$s-$st.err" || echo "KPROF $s $st ncu failed: $(tail -2 "$OUT/ncu-$s-$st.err")"
        # the CSV's "Kernel Name", "Metric Unit" and "Metric Value" columns
        # (the header follows ncu's own lines)
        awk -F'","' -v set="$s" -v st="$st" '
            !kn && /"Kernel Name"/ { for (i = 1; i <= NF; i++) { gsub(/"/, "", $i)
                          if ($i == "Kernel Name") kn = i; if ($i == "Metric Unit") mu = i; if ($i == "Metric Value") mv = i }
                      next }
            kn && mv && $0 ~ /gpu__time_duration/ {
                k = $kn; sub(/\(.*/, "", k); sub(/.* /, "", k); sub(/<.*/, "", k)
                v = $mv; gsub(/[",]/, "", v); u = $mu
                v *= u ~ /^(ms|msecond)$/ ? 1e6 : u ~ /^(us|usecond)$/ ? 1e3 : u ~ /^(s|second)$/ ? 1e9 : 1
                n[k]++; sum[k] += v; if (v > mx[k]) mx[k] = v; if (k ~ /^kp_/) kp += v }
            END { for (k in n) printf "KPROF %s %s %s launches=%d sum_us=%.1f max_us=%.1f\n", set, st, k, n[k], sum[k] / 1000, mx[k] / 1000
                  printf "KPROF %s %s kp_all sum_us=%.1f\n", set, st, kp / 1000 }' "$csv" | sort
        [ -n "${KP_DETAIL:-}" ] || continue
        rep=$OUT/detail-$s-$st
        "$NCU" --clock-control none --cache-control none -k "regex:$KP_DETAIL" --section SpeedOfLight \
            --section WarpStateStats --section SchedulerStats --section MemoryWorkloadAnalysis --section Occupancy \
            --section LaunchStats --section SourceCounters --import-source yes -f -o "$rep" \
            "$ESS" run --backend cuda --volume "$vol" --tf "$tf" --structure "$st" --size 64x64 --frames 1 \
            >"$rep.log" 2>&1 || echo "KPROF $s $st detail failed: $(tail -2 "$rep.log")"
        "$NCU" -i "$rep.ncu-rep" --page details >"$rep.txt" 2>&1
        "$NCU" -i "$rep.ncu-rep" --page source --csv --print-source sass >"$rep-sass.csv" 2>&1 ||
            echo "KPROF $s $st: no source page ($(head -c 200 "$rep-sass.csv"))"
    done
done

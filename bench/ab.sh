#!/usr/bin/env bash
# bench/ab.sh: an A/B of two builds of essbench on the same machine, run
# alternately (A B A B ...) so that drift on the machine hits both alike.
# Not a test. Per run one line on stdout:
#   AB <label> <data set> <structure> <rep> fps=<fps> ms_mean=<ms> samples=<n> build_ms=<ms>
# from essbench's one-line summary.
#
# Environment: A_BUILD, B_BUILD (build directories, each with essbench and
# its plugins; default build), A_LABEL, B_LABEL (default A, B), AB_SETS
# (datasets.txt ids, default nbody1k), AB_STRUCTS (default "grid hybrid"),
# AB_REPS (2), AB_BACKEND (cuda), AB_SIZE (1024x1024), AB_FRAMES (36);
# k-d trees and hybrids are built on the CPU (--build-backend omp) unless
# AB_BUILD_BACKEND says otherwise; DATA_DIR (out/bench-data).
set -euo pipefail
A_BUILD=${A_BUILD:-build}
B_BUILD=${B_BUILD:-build}
DATA=${DATA_DIR:-out/bench-data}
ESS=$A_BUILD/essbench
mkdir -p "$DATA"
. bench/dataset.sh
for set in ${AB_SETS:-nbody1k}; do
    set_info "$set"
    for s in ${AB_STRUCTS:-grid hybrid}; do
        bopt=()
        case $s in kd-* | kd | hybrid) bopt=(--build-backend "${AB_BUILD_BACKEND:-omp}") ;; esac
        for rep in $(seq 1 "${AB_REPS:-2}"); do
            for side in A B; do
                if [ $side = A ]; then dir=$A_BUILD label=${A_LABEL:-A}; else dir=$B_BUILD label=${B_LABEL:-B}; fi
                line=$(ESSBENCH_PLUGIN_PATH=$dir "$dir/essbench" run --backend "${AB_BACKEND:-cuda}" \
                    ${bopt[@]+"${bopt[@]}"} --volume "$vol" --tf "$tf" --structure "$s" \
                    --size "${AB_SIZE:-1024x1024}" --frames "${AB_FRAMES:-36}" 2>&1 | tail -1) || true   # a failed run is reported below
                fps=$(echo "$line" | sed -n 's/.* fps=\([^ ]*\).*/\1/p')
                ms=$(echo "$line" | sed -n 's/.* ms_mean=\([^ ]*\).*/\1/p')
                smp=$(echo "$line" | sed -n 's/.* samples_per_frame=\([^ ]*\).*/\1/p')
                bms=$(echo "$line" | sed -n 's/.* build_ms=\([^ ]*\).*/\1/p')
                if [ -n "$fps" ]; then
                    echo "AB $label $set $s $rep fps=$fps ms_mean=$ms samples=$smp build_ms=$bms"
                else
                    echo "AB $label $set $s $rep failed: $line"
                fi
            done
        done
    done
done

#!/usr/bin/env bash
# bench/variant-check.sh OUTDIR PHASE: a GPU machine's check of a variant of
# the code (a branch or a pending patch, bench/pending/) against this
# checkout, for device calls short enough to make when GPUs are scarce. Not a
# test: nothing here passes or fails on a time.
#
# Made here, before the call: scripts/carry-debs.sh (.carry/debs, .carry/bin)
# and .carry/v/$VARIANT.tar, the variant's tree (no build/), e.g. for a branch
#   mkdir -p .carry/v && git worktree add /tmp/pv BRANCH &&
#   (cd /tmp/pv && tar -cf "$OLDPWD/.carry/v/BRANCH.tar" --exclude=.git --exclude=./build .)
# (a patch: git worktree add /tmp/pv REV && git -C /tmp/pv apply P.patch).
# Then one call with carry [".carry"]:
#   VARIANT=BRANCH bash bench/variant-check.sh $OUT PHASE
#
# PHASE test: both trees built side by side (scripts/device-check.sh), the
#   variant's every unit-test binary with the GPU tests on, then this
#   checkout's, then the data sets generated (out/bench-data).
# PHASE bench (best as the next call, on the still warm machine: it builds
#   only what a fresh one lacks): render A/B of grid and hybrid (bench/ab.sh,
#   this checkout A, the variant B), then k-d builds on the GPU: LBVH and
#   kd-mls32 of this checkout, kd-mls32 of the variant with programmatic
#   dependent launch and without (ESSBENCH_CUDA_KD_NO_PDL=1) and the other
#   runs of KD_VARIANT_ENVS, kd-shallow of
#   both; per run a KD line with the device ms (the build's event-timed
#   phases), split, nodes and the build's total_ms.
# PHASE short / tiny: test and bench in one call for 9 / 6 minutes of device
#   time (fewer tests, sets and repetitions).
# Environment: VARIANT (the tar's name; none, the default: this checkout
#   alone, its tests, its A/B against itself); KD_VARIANT_ENVS, the variant's other kd-mls32 runs
#   as label:ASSIGNMENT (default nopdl:ESSBENCH_CUDA_KD_NO_PDL=1
#   notail:ESSBENCH_CUDA_KD_TAIL=0; a variant that lacks a knob ignores it);
#   VC_SETS, VC_ONLY (the phase's data sets, the variant's tests), VC_AB=0
#   (no render A/B), VC_AB_STRUCTS (its structures, "grid hybrid"); the A/B
#   also takes bench/ab.sh's AB_BUILD_BACKEND.
set -uo pipefail
OUT=${1:?usage: bench/variant-check.sh OUTDIR test|bench|short|tiny}
PHASE=${2:-test}
cd "$(dirname "$0")/.."
VARIANT=${VARIANT:-none}
KD_VARIANT_ENVS=${KD_VARIANT_ENVS:-nopdl:ESSBENCH_CUDA_KD_NO_PDL=1 notail:ESSBENCH_CUDA_KD_TAIL=0}
T=/tmp/variant-check
V=/tmp/variant/$VARIANT
# VARIANT=none: this checkout alone (its tests; the A/B's B is itself again)
[ "$VARIANT" = none ] && V=$PWD
mkdir -p "$T" "$OUT"
SETS="nbody256 nbody512 menger729 nbody1k" REPS=2 KREPS="1 2 3" AB_END=330 KD_END=560 TEST_END=280 ONLY=""
case $PHASE in
    test | bench) ;;
    short) SETS="nbody256 nbody512 menger729" REPS=1 KREPS="1 2" AB_END=360 KD_END=470 TEST_END=230 ;;
    tiny) SETS="nbody512 nbody256" REPS=1 KREPS="1 2" AB_END=290 KD_END=320 TEST_END=170
          ONLY="test_cuda_tree test_hybrid test_cuda_kd" ;;
    *) echo "variant-check: unknown phase '$PHASE'" >&2; exit 2 ;;
esac
SETS=${VC_SETS:-$SETS} ONLY=${VC_ONLY:-$ONLY}

# Both builds (the variant's in the background), unless already here.
if [ "$VARIANT" != none ] && ! [ -x $V/build/essbench ]; then
    [ -f .carry/v/$VARIANT.tar ] || { echo "variant-check: no .carry/v/$VARIANT.tar" >&2; exit 2; }
    mkdir -p $V/.carry
    tar -xf .carry/v/$VARIANT.tar -C $V
    cp -r .carry/debs .carry/bin $V/.carry/
    (cd $V && TESTS=0 BENCH=0 timeout 250 scripts/device-check.sh $T/build-$VARIANT >$T/build-$VARIANT.txt 2>&1
     echo "BUILD $VARIANT rc=$?" >>$T/build-$VARIANT.txt) &
fi
if ! [ -x build/essbench ] || [ $PHASE != bench ]; then
    TESTS=0 BENCH=0 timeout 250 scripts/device-check.sh $T/main >$T/build-main.txt 2>&1
    echo "BUILD main rc=$? at ${SECONDS}s"
    tail -3 $T/build-main.txt
    grep -E "H100|H200" $T/main/device.txt | head -2
    cp $T/main/device.txt "$OUT/device.txt"
fi
wait
tail -2 $T/build-$VARIANT.txt 2>/dev/null

# Tests: the variant's first (it is what may land), then this checkout's.
if [ $PHASE != bench ]; then
    (cd $V && TEST_ONLY="$ONLY" TESTS=cuda BENCH=0 TEST_TIMEOUT=150 timeout $TEST_END \
        scripts/device-check.sh $T/t-$VARIANT >$T/check-$VARIANT.txt 2>&1
     echo "CHECK $VARIANT rc=$?" >>$T/check-$VARIANT.txt)
    echo "== $VARIANT at ${SECONDS}s"
    tail -45 $T/check-$VARIANT.txt
    cp $T/t-$VARIANT/tests.log "$OUT/$VARIANT-tests.log" 2>/dev/null
fi
if [ $PHASE = test ]; then
    TESTS=cuda BENCH=0 TEST_TIMEOUT=150 timeout $((520 - SECONDS)) scripts/device-check.sh $T/main >$T/check-main.txt 2>&1
    echo "CHECK main rc=$? at ${SECONDS}s"
    tail -30 $T/check-main.txt
    cp $T/main/tests.log "$OUT/main-tests.log" 2>/dev/null
fi

ESS=build/essbench
export ESSBENCH_PLUGIN_PATH=build
DATA=out/bench-data
mkdir -p $DATA
. bench/dataset.sh
. bench/stats.sh
for s in $SETS; do [ $SECONDS -lt 560 ] && set_info "$s"; done
echo "data at ${SECONDS}s: $(ls $DATA)"
[ $PHASE = test ] && { echo "END test at ${SECONDS}s"; exit 0; }

[ "${VC_AB:-1}" = 0 ] || AB_SETS="$SETS" AB_STRUCTS="${VC_AB_STRUCTS:-grid hybrid}" AB_REPS=$REPS A_LABEL=main B_LABEL=$VARIANT B_BUILD=$V/build \
    timeout $((AB_END - SECONDS)) bench/ab.sh >"$OUT/ab.txt" 2>&1
cat "$OUT/ab.txt" 2>/dev/null
kd() { # label build env-assignment set structure
    local js=$T/kd-$1-$4-$5-$RANDOM.json dev=0 p v
    if env $3 ESSBENCH_PLUGIN_PATH=$2 CUDA_MODULE_LOADING=EAGER timeout 60 $2/essbench run --backend cuda --volume "$vol" \
        --tf "$tf" --structure $5 --size 64x64 --frames 1 --stats $js >/dev/null 2>$T/kd-err.txt; then
        for p in classify cells split tasks order numbering compact morton sort hierarchy boxes layout; do
            v=$(phase_of $js $p)
            dev=$(awk -v a=$dev -v b=${v:-0} 'BEGIN { printf "%.4f", a + b }')
        done
        echo "KD $1 $4 $5 dev_ms=$dev split=$(phase_of $js split) tasks=$(phase_of $js tasks) order=$(phase_of $js order) numbering=$(phase_of $js numbering) nodes=$(scripts/json-field.sh $js nodes)" \
             "total_ms=$(scripts/json-field.sh $js total_ms)"
    else
        echo "KD $1 $4 $5 FAILED $(tail -2 $T/kd-err.txt)"
    fi
}
for s in $SETS; do
    [ $SECONDS -lt $KD_END ] || break
    set_info "$s"
    for r in $KREPS; do
        kd main build "" $s lbvh
        kd main build "" $s kd-mls32
        [ "$VARIANT" = none ] && continue
        kd $VARIANT $V/build "" $s kd-mls32
        for e in $KD_VARIANT_ENVS; do kd $VARIANT-${e%%:*} $V/build ${e#*:} $s kd-mls32; done
    done
    kd main build "" $s kd-shallow
    [ "$VARIANT" = none ] || kd $VARIANT $V/build "" $s kd-shallow
done 2>&1 | tee "$OUT/kd.txt"
echo "END $PHASE at ${SECONDS}s"

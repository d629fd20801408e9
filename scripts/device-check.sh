#!/usr/bin/env bash
# scripts/device-check.sh OUTDIR: the GPU machine's check. Builds everything
# (CUDA=1), runs the whole test suite with the GPU tests enabled, then
# bench/gpu.sh; logs go to OUTDIR (device.txt build.log tests.log bench.log
# gpu-results.md error-results.md, and work.tgz / work-error.tgz with the
# per-run stats).
#
# That machine has nvcc but no Debian packages and no network: cmocka and
# libpng come as .deb files carried in .carry/debs (made here with
# `cd .carry/debs && apt-get download libcmocka0 libcmocka-dev libpng16-16
# libpng-dev libopenexr-3-1-30 libopenexr-dev`), unpacked into .carry/prefix
# (never into /). libpng and OpenEXRCore are wired in by overriding
# IMG_CFLAGS/IMG_LIBS (that machine may have no pkg-config); both need the
# system's libz.so.1. Without it (or without the .debs) PNG and EXR are off
# (PNG=0 EXR=0), images report "built without ... support" there and the CLI
# tests that write images fail.
#
# Environment: BENCH=0 skips the benchmark; TESTS=0 skips the tests,
# TESTS=cuda runs only the unit-test binaries build/tests/test_* (GPU tests
# enabled; no CLI tests; each under TEST_TIMEOUT seconds, default 300), and with SANITIZE=1 once
# more under compute-sanitizer (sanitize.log); SETS, FILTERS, STRUCTS, FRAMES,
# SIZE, STEP, CELL, DENSE, DENSE_SIZES, TUNE pass to bench/gpu.sh. TEST_ONLY (names, e.g.
# "test_cuda_tree") limits TESTS=cuda to those binaries. PROFILE=1 then runs bench/gpu-profile.sh
# (Nsight Compute; its PROF_* variables pass through).
set -uo pipefail
OUTDIR=${1:?usage: scripts/device-check.sh OUTDIR}
cd "$(dirname "$0")/.."
ROOT=$PWD
mkdir -p "$OUTDIR"
OUTDIR=$(cd "$OUTDIR" && pwd)
BUILD=${BUILD:-build}
PREFIX=$ROOT/.carry/prefix
LIB=$PREFIX/usr/lib/x86_64-linux-gnu

# That machine's image was never seen to hold make: a make carried in
# .carry/bin (a Debian make, needing glibc 2.27) stands in where it has none.
if ! command -v make >/dev/null && [ -x .carry/bin/make ]; then
    export PATH="$PATH:$ROOT/.carry/bin"
fi

{
    date -u
    nvidia-smi
    command -v nvcc && nvcc --version
    gcc --version | head -1
    command -v make && make --version | head -1
    echo "cores: $(nproc)"
} >"$OUTDIR/device.txt" 2>&1

# cmocka from the carried .debs: dpkg -x where dpkg exists, else ar + tar.
mkdir -p "$PREFIX"
for deb in .carry/debs/*.deb; do
    [ -e "$deb" ] || { echo "device-check: no .deb files in .carry/debs" >&2; exit 1; }
    if command -v dpkg >/dev/null; then
        dpkg -x "$deb" "$PREFIX"
    else
        tmp=$(mktemp -d)
        (cd "$tmp" && ar x "$ROOT/$deb" && tar -xf data.tar.* -C "$PREFIX")
        rm -rf "$tmp"
    fi
done

MK=(make -j"$(nproc)" "BUILD=$BUILD" CUDA=1 "EXTRA_CFLAGS=-I$PREFIX/usr/include"
    "EXTRA_LDFLAGS=-L$LIB -Wl,-rpath,$LIB")
have_z=0
for z in /lib/x86_64-linux-gnu/libz.so.1 /usr/lib/x86_64-linux-gnu/libz.so.1 /usr/lib64/libz.so.1 /lib64/libz.so.1; do
    [ -e "$z" ] && have_z=1
done
img_cflags="" img_libs=""
if [ $have_z = 1 ] && [ -e "$LIB/libpng16.so.16" ]; then
    img_cflags="-DESS_HAVE_PNG -I$PREFIX/usr/include/libpng16"
    img_libs="-L$LIB -lpng16"
fi
if [ $have_z = 1 ] && [ -e "$LIB/libOpenEXRCore-3_1.so" ]; then
    img_cflags="$img_cflags -DESS_HAVE_EXR"
    img_libs="$img_libs -L$LIB -lOpenEXRCore-3_1"
fi
echo "image libraries: ${img_libs:-none}" >>"$OUTDIR/device.txt"
MK+=("IMG_CFLAGS=$img_cflags" "IMG_LIBS=$img_libs")
mapfile -t tests < <(ls tests/test_*.c | sed "s|^tests/|$BUILD/tests/|; s|\.c\$||")
echo "+ ${MK[*]} all ${tests[*]}" >"$OUTDIR/build.log"
if ! "${MK[@]}" all "${tests[@]}" >>"$OUTDIR/build.log" 2>&1; then
    echo "device-check: build failed (build.log):"
    tail -40 "$OUTDIR/build.log"
    exit 1
fi
echo "device-check: build ok"
rc=0
if [ "${TESTS:-1}" = cuda ]; then
    # Every unit-test binary: the structure tests (kd, lbvh, hybrid) render
    # on CUDA too.
    for t in "${tests[@]}"; do
        [ -n "${TEST_ONLY:-}" ] && ! [[ " $TEST_ONLY " == *" $(basename "$t") "* ]] && continue
        echo "== $t"
        ESSBENCH_PLUGIN_PATH=$BUILD timeout "${TEST_TIMEOUT:-300}" "$t" || { e=$?; rc=1; echo "== $t: exit $e"; }
    done >"$OUTDIR/tests.log" 2>&1
    grep -E '^== |^\[  (FAILED|SKIPPED|PASSED) *\]|case [0-9]' "$OUTDIR/tests.log" | head -60
    # On a GPU machine a skipped GPU test is a driver or device problem, not
    # a pass: say so, and fail (test_no_device is the one that skips where a
    # device is there; cmocka's summary lines count, they name no test).
    if grep -E '^\[  SKIPPED \] ' "$OUTDIR/tests.log" | grep -vE 'test_no_device|test\(s\)' | grep -q .; then
        echo "device-check: GPU tests were skipped on this machine (tests.log)"
        rc=1
    fi
    # SANITIZE=1: the GPU tests once more under compute-sanitizer (memcheck,
    # then racecheck for the shared-memory kernels), when it is installed.
    if [ "${SANITIZE:-0}" = 1 ]; then
        san=$(command -v compute-sanitizer || ls /usr/local/cuda/bin/compute-sanitizer 2>/dev/null || true)
        if [ -z "$san" ]; then
            echo "device-check: SANITIZE=1 but no compute-sanitizer here"
        else
            for tool in memcheck racecheck; do
                for t in "$BUILD"/tests/test_cuda*; do
                    echo "== $tool $t"
                    ESSBENCH_PLUGIN_PATH=$BUILD timeout "${TEST_TIMEOUT:-300}" "$san" --tool "$tool" \
                        --error-exitcode 9 "$t" || { e=$?; rc=1; echo "== $tool $t: exit $e"; }
                done
            done >"$OUTDIR/sanitize.log" 2>&1
            grep -E '^== |ERROR SUMMARY|RACECHECK SUMMARY|^=========  ' "$OUTDIR/sanitize.log" | head -60
        fi
    fi
elif [ "${TESTS:-1}" != 0 ]; then
    # The whole suite (unit tests, then tests/cli), GPU tests enabled.
    BUILD=$BUILD ESSBENCH_PLUGIN_PATH=$BUILD tests/run.sh "${tests[@]}" >"$OUTDIR/tests.log" 2>&1 || rc=1
    grep -E '^\[  (FAILED|SKIPPED) \]|passed, .* failed|^\[ CLI|FAIL|Error|error' "$OUTDIR/tests.log" | sort -u | head -40
    tail -1 "$OUTDIR/tests.log"
fi
if [ "${BENCH:-1}" != 0 ]; then
    BUILD=$BUILD bench/gpu.sh "$OUTDIR" >"$OUTDIR/bench.log" 2>&1 || { rc=1; echo "device-check: bench failed:"; tail -20 "$OUTDIR/bench.log"; }
    sed -n '/^| /p' "$OUTDIR/bench.log"
fi
if [ "${PROFILE:-0}" = 1 ]; then
    BUILD=$BUILD bench/gpu-profile.sh "$OUTDIR" >"$OUTDIR/profile.log" 2>&1 ||
        { rc=1; echo "device-check: profile failed"; }
    grep '^PROF' "$OUTDIR/profile.log" || tail -20 "$OUTDIR/profile.log"
fi
for w in work work-error; do
    [ -d "$OUTDIR/$w" ] && tar -czf "$OUTDIR/$w.tgz" -C "$OUTDIR" "$w" && rm -rf "${OUTDIR:?}/$w"
done
exit $rc

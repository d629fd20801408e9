#!/usr/bin/env bash
# Runs the cmocka unit-test binaries given as arguments, then every
# tests/cli/*.sh script, and closes with one line: "N passed, N failed".
# GPU tests skip themselves (cmocka skip) where no device is available.
set -u
BUILD=${BUILD:-build}
export ESSBENCH_PLUGIN_PATH=${ESSBENCH_PLUGIN_PATH:-$BUILD}
export ESSBENCH=${ESSBENCH:-$BUILD/essbench}
passed=0 failed=0 skipped=0
failures=()
for t in "$@"; do
    log=$(mktemp)
    if "$t" >"$log" 2>&1; then st=0; else st=$?; fi
    cat "$log"
    # cmocka's own summary lines give the counts.
    p=$(grep -o '\[  PASSED  \] [0-9]* test' "$log" | tail -1 | tr -dc '0-9')
    s=$(grep -o '\[  SKIPPED \] [0-9]* test' "$log" | tail -1 | tr -dc '0-9')
    f=$(grep -o '\[  FAILED  \] [0-9]* test' "$log" | tail -1 | tr -dc '0-9')
    passed=$((passed + ${p:-0})); skipped=$((skipped + ${s:-0})); failed=$((failed + ${f:-0}))
    if [ "$st" -ne 0 ] && [ -z "$f" ]; then failed=$((failed + 1)); fi
    [ "$st" -ne 0 ] && failures+=("$t")
    rm -f "$log"
done
for s in tests/cli/*.sh; do
    [ -e "$s" ] || continue
    if bash "$s"; then
        passed=$((passed + 1)); echo "[ CLI OK   ] $s"
    else
        failed=$((failed + 1)); failures+=("$s"); echo "[ CLI FAIL ] $s"
    fi
done
[ ${#failures[@]} -gt 0 ] && printf 'failed: %s\n' "${failures[@]}"
echo "$passed passed, $failed failed, $skipped skipped"
[ "$failed" -eq 0 ]

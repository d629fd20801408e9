# Helpers for the end-to-end CLI scripts (sourced).
set -u
ESS=${ESSBENCH:-build/essbench}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
fails=0

# expect CODE PATTERN -- ARGS...: runs essbench ARGS, checks the exit code,
# that stderr has one line matching PATTERN (extended regex), and that none
# of the outputs named in $T/out.* exist afterwards.
expect() {
    local code=$1 pattern=$2
    shift 3
    rm -f "$T"/out.*
    "$ESS" "$@" >"$T/stdout" 2>"$T/stderr"
    local got=$?
    local why=""
    [ "$got" -eq "$code" ] || why="exit $got, wanted $code"
    if [ -z "$why" ] && [ "$code" -ne 0 ]; then
        grep -Eq -- "$pattern" "$T/stderr" || why="stderr does not match /$pattern/"
        [ "$(wc -l <"$T/stderr")" -eq 1 ] || why="stderr is not one line"
        ls "$T"/out.* "$T"/.out.* >/dev/null 2>&1 && why="an output file was left behind"
    fi
    if [ -n "$why" ]; then
        echo "FAIL: essbench $*: $why" >&2
        sed 's/^/  stderr: /' "$T/stderr" >&2
        fails=$((fails + 1))
    fi
}

finish() {
    [ "$fails" -eq 0 ] || { echo "$fails failure(s) in $0" >&2; exit 1; }
}

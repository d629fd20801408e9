# bench/stats.sh: sourced by the benchmark scripts. The build phases of one of
# essbench's --stats files (one member per line), without needing python.

# The build's phases as "name ms, ..." (empty for none).
phases_of() {
    awk '/"phases_ms": *\{ *\}/ { exit } /"phases_ms": *\{/ { on = 1; next } on && /\}/ { exit }
         on { l = $0; gsub(/[" ,]/, "", l); split(l, a, ":"); printf "%s%s %.3f", (n++ ? ", " : ""), a[1], a[2] }' "$1"
}

# One phase of the build, in ms (empty when absent).
phase_of() {
    awk -v k="$2" '/"phases_ms": *\{ *\}/ { exit } /"phases_ms": *\{/ { on = 1; next } on && /\}/ { exit }
         on { l = $0; gsub(/[" ,]/, "", l); split(l, a, ":"); if (a[1] == k) { print a[2]; exit } }' "$1"
}

#!/usr/bin/env bash
# The happy paths end to end: gen -> info -> run (every output) -> compare,
# plus --help/--version, and the formats of stats JSON and the fps log.
. "$(dirname "$0")/lib.bash"
field=scripts/json-field.sh
check() { if ! eval "$1"; then echo "FAIL: $2" >&2; fails=$((fails + 1)); fi; }

"$ESS" --version | grep -Eq '^essbench [0-9]' || { echo "FAIL: --version"; fails=$((fails + 1)); }
for c in run info gen compare backends; do
    "$ESS" $c --help | grep -q "usage: essbench $c" || { echo "FAIL: $c --help"; fails=$((fails + 1)); }
done
"$ESS" run --list-structures | grep -q '^naive' || { echo "FAIL: --list-structures"; fails=$((fails + 1)); }

"$ESS" gen shells -o "$T/d" --size 40 >/dev/null
V="$T/d/shells_40x40x40_uint8.raw"
check '[ -s "$V" ] && [ -s "$T/d/shells_40x40x40_uint8.nhdr" ]' "gen wrote the raw and the header"
printf 'essbench-tf 1\n0 0 0 0 0\n100 0 0 0 0\n180 1 0.5 0.2 0.2\n255 1 1 1 0.4\n' >"$T/s.tf"

"$ESS" info --volume "$T/d/shells_40x40x40_uint8.nhdr" --tf "$T/s.tf" --backend omp >"$T/info.json"
for k in dims type value_range nonfinite occupied_fraction nonempty_bricks; do
    check 'grep -q "\"$k\":" "$T/info.json"' "info has $k"
done
occ=$($field "$T/info.json" occupied_fraction)
check 'awk -v o="$occ" "BEGIN { exit !(o > 0 && o < 0.5) }"' "occupied_fraction $occ in (0, 0.5)"

for s in naive grid; do
    "$ESS" run --volume "$V" --tf "$T/s.tf" --structure $s --backend omp --size 64x48 --frames 3 \
        --stats "$T/$s.json" --fps-log "$T/$s.csv" --image "$T/$s-%d.png" --image "$T/$s.exr" 2>"$T/err" ||
        { echo "FAIL: run $s"; cat "$T/err"; fails=$((fails + 1)); }
done
# --image given twice: the last wins; the frames of the first are not written
for s in naive grid; do
    check '[ -s "$T/$s.exr" ] && [ ! -e "$T/$s-0.png" ]' "last --image wins for $s"
    "$ESS" run --volume "$V" --tf "$T/s.tf" --structure $s --backend omp --size 64x48 --frames 3 \
        --image "$T/$s-%d.png" >"$T/summary" || fails=$((fails + 1))
    check 'grep -q "structure=$s .*fps=" "$T/summary"' "summary line for $s"
    for f in 0 1 2; do check '[ -s "$T/$s-$f.png" ]' "frame $f image of $s"; done
    check '[ "$(head -1 "$T/$s.csv")" = "frame,azimuth_deg,ms,fps,samples" ]' "fps log header"
    check '[ "$(wc -l <"$T/$s.csv")" -eq 4 ]' "fps log has 3 frames"
    for k in version volume path dims type spacing value_range tf entries structure build_backend \
        render_backend device occupied_fraction build total_ms phases_ms render width height frames step \
        ert ms_mean ms_median ms_min ms_max fps_mean samples_per_frame; do
        check 'grep -q "\"$k\":" "$T/$s.json"' "stats of $s has $k"
    done
done
check 'grep -q "\"cell_size\": 16" "$T/grid.json" && grep -q "\"occupied_cells\":" "$T/grid.json"' "grid stats"
check 'grep -q "\"ranges\":" "$T/grid.json" && grep -q "\"remap\":" "$T/grid.json"' "grid phases ranges and remap"
check '[ "$($field "$T/grid.json" ert)" = null ]' "ert off by default"
ns=$($field "$T/naive.json" samples_per_frame); gs=$($field "$T/grid.json" samples_per_frame)
check 'awk -v n="$ns" -v g="$gs" "BEGIN { exit !(g < n) }"' "grid takes fewer samples ($gs < $ns)"

# Skipping changes no pixel: naive and grid images are identical.
for f in 0 1 2; do
    "$ESS" compare "$T/naive-$f.png" "$T/grid-$f.png" >"$T/cmp.json"
    check 'grep -q "\"identical_fraction\": 1[,}]" "$T/cmp.json" || grep -q "identical_fraction\": 1" "$T/cmp.json"' "frame $f identical"
done
"$ESS" compare "$T/naive.exr" "$T/grid.exr" | grep -q '"max_abs": 0' || { echo "FAIL: exr identical"; fails=$((fails + 1)); }
check '[ -z "$(ls -A "$T" | grep "^\.")" ]' "no temporary files left"
finish

#!/usr/bin/env bash
# make demo: generates the embedded default scene (N-body 256^3 and a Menger
# sponge 243^3, TFs from tf/), runs every structure on the best available
# backend (a short orbit at 512x512) and prints a table. Outputs: out/demo/.
set -euo pipefail
BUILD=${BUILD:-build}
ESS=${ESSBENCH:-$BUILD/essbench}
OUT=${DEMO_OUT:-out/demo}
FRAMES=${DEMO_FRAMES:-8}
field=scripts/json-field.sh
ext=png
"$ESS" run --help | grep -q . || exit 1
if ! "$ESS" compare --help >/dev/null 2>&1; then ext=exr; fi
mkdir -p "$OUT/data"
[ -f "$OUT/data/nbody_256x256x256_uint8.raw" ] || "$ESS" gen nbody -o "$OUT/data" --size 256 --seed 1 >/dev/null
[ -f "$OUT/data/menger_243x243x243_uint8.raw" ] || "$ESS" gen menger -o "$OUT/data" --size 243 --level 5 >/dev/null
"$ESS" backends || true
echo
structures=$("$ESS" run --list-structures | awk '{print $1}')
printf '%-8s %-10s %-8s %10s %9s %16s %12s %10s\n' scene structure backend build_ms fps samples/frame rmse_vs_naive identical
for scene in nbody menger; do
    case $scene in
        nbody) vol="$OUT/data/nbody_256x256x256_uint8.raw"; tf=tf/nbody.tf ;;
        menger) vol="$OUT/data/menger_243x243x243_uint8.raw"; tf=tf/menger.tf ;;
    esac
    for s in $structures; do
        base="$OUT/$scene-$s"
        "$ESS" run --volume "$vol" --tf "$tf" --structure "$s" --size 512x512 --frames "$FRAMES" \
            --stats "$base.json" --fps-log "$base.csv" --image "$base.$ext"
        if [ "$s" = naive ]; then
            rmse=0 ident=1
        else
            cmp=$("$ESS" compare "$OUT/$scene-naive.$ext" "$base.$ext" | tr -d '{}" ')
            rmse=$(echo "$cmp" | tr ',' '\n' | sed -n 's/^rmse://p')
            ident=$(echo "$cmp" | tr ',' '\n' | sed -n 's/^identical_fraction://p')
        fi
        printf '%-8s %-10s %-8s %10.2f %9.2f %16.0f %12s %10s\n' "$scene" "$s" \
            "$($field "$base.json" render_backend)" "$($field "$base.json" total_ms)" \
            "$($field "$base.json" fps_mean)" "$($field "$base.json" samples_per_frame)" "$rmse" "$ident"
    done
done
echo
echo "outputs (stats, fps logs, images) in $OUT/"

#!/usr/bin/env bash
# bench/lbvh-cpu.sh: OpenMP LBVH build time (8^3 bricks) on N-body 256^3,
# 512^3, 1024^3 and the Menger sponge 729^3 (level 6), with the tree's nodes
# and height, beside the paper's figures (Zellmann, Table 1: LBVH nodes and
# height; Table 2: LBVH build seconds on a Titan V GPU). Prints a markdown
# table; appends nothing. A benchmark, not a test: nothing here passes or
# fails. Build time is the backend's own build.total_ms (classification
# included), the median of REPS runs (default 3).
#   SIZES="256 512"  restrict the N-body sizes   MENGER=0  skip the sponge
#   THREADS=N        CPU threads (default: all)  DATA_DIR  generated volumes
set -euo pipefail
BUILD=${BUILD:-build}
ESS=${ESSBENCH:-$BUILD/essbench}
DATA=${DATA_DIR:-out/bench-data}
OUT=${BENCH_OUT:-out/bench-lbvh}
SIZES=${SIZES:-256 512 1024}
MENGER=${MENGER:-1}
REPS=${REPS:-3}
threads=${THREADS:-$(nproc)}
field=scripts/json-field.sh
mkdir -p "$DATA" "$OUT"

# paper: nodes, height (Table 1), GPU build seconds (Table 2)
paper() {
    case $1 in
        nbody256) echo "8753 16 0.001" ;;
        nbody512) echo "41699 19 0.003" ;;
        nbody1024) echo "127572 22 0.016" ;;
        menger729) echo "2002859 22 0.029" ;;
        *) echo "- - -" ;;
    esac
}

scenes=()
for n in $SIZES; do scenes+=("nbody$n"); done
[ "$MENGER" = 0 ] || scenes+=("menger729")

cpu=$(sed -n 's/^model name[^:]*: //p' /proc/cpuinfo | head -1)
table="| data set | build ms (median of $REPS) | classify ms | rest ms | nodes | height | paper nodes | paper height | paper build ms (Titan V) |
|---|---|---|---|---|---|---|---|---|"
for s in "${scenes[@]}"; do
    case $s in
        nbody*)
            n=${s#nbody}
            vol="$DATA/nbody_${n}x${n}x${n}_uint8.raw"
            [ -f "$vol" ] || "$ESS" gen nbody -o "$DATA" --size "$n" >/dev/null
            tf=tf/nbody.tf name="N-body ${n}^3" ;;
        menger729)
            vol="$DATA/menger_729x729x729_uint8.raw"
            [ -f "$vol" ] || "$ESS" gen menger -o "$DATA" --size 729 --level 6 >/dev/null
            tf=tf/menger.tf name="Menger 729^3 (level 6)" ;;
    esac
    totals=() classes=()
    for r in $(seq 1 "$REPS"); do
        json="$OUT/$s-$r.json"
        "$ESS" run --structure lbvh --backend omp --threads "$threads" --volume "$vol" --tf "$tf" \
            --frames 1 --size 64x64 --stats "$json" >/dev/null
        totals+=("$($field "$json" total_ms)")
        # the build's own classify phase (the first "classify" key is the stats pass)
        classes+=("$(sed -n '/"phases_ms"/,/}/p' "$json" | grep -m1 '"classify"' | sed 's/.*: *//; s/,$//')")
    done
    med() { printf '%s\n' "$@" | sort -g | awk '{ a[NR] = $1 } END { print a[int((NR + 1) / 2)] }'; }
    total=$(med "${totals[@]}")
    class=$(med "${classes[@]}")
    nodes=$($field "$json" nodes 2>/dev/null || echo -)
    height=$($field "$json" height 2>/dev/null || echo -)
    read -r pn ph pb <<<"$(paper "$s")"
    row=$(awk -v name="$name" -v t="$total" -v c="$class" -v nodes="${nodes:--}" -v h="${height:--}" \
        -v pn="$pn" -v ph="$ph" -v pb="$pb" \
        'BEGIN { printf "| %s | %.1f | %.1f | %.1f | %s | %s | %s | %s | %s |", name, t, c, t - c, nodes, h, pn, ph, (pb == "-" ? "-" : pb * 1000) }')
    table="$table
$row"
done
echo "### OpenMP LBVH build, $(date -u +%Y-%m-%d), $cpu, $threads threads"
echo
echo "Command: \`bench/lbvh-cpu.sh\` (\`essbench run --structure lbvh --backend omp --threads $threads --frames 1 --size 64x64 --stats F.json\`, build.total_ms)"
echo
echo "$table"

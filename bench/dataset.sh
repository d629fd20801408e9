# bench/dataset.sh: sourced by the benchmark scripts (run from the repo root).
# set_info ID: the data set's .raw path, its TF and a display name, from
# datasets.txt, into the globals vol, tf, name; a volume not yet in $DATA is
# generated or downloaded by scripts/fetch-datasets.sh. Needs DATA (the data
# directory) and ESS (the essbench binary that generates).
set_info() {
    local line
    line=$(awk -v id="$1" '$1 == id' datasets.txt)
    [ -n "$line" ] || { echo "$(basename "$0"): no data set '$1' in datasets.txt" >&2; exit 1; }
    vol="$DATA/$(echo "$line" | awk '{print $2}')"
    tf=$(echo "$line" | awk '{print $6}')
    name="$1 ($(echo "$line" | awk '{print $3}'))"
    [ -f "$vol" ] || DATA_DIR="$DATA" ESSBENCH="$ESS" scripts/fetch-datasets.sh "$1" >/dev/null
}

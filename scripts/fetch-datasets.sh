#!/usr/bin/env bash
# Fetch or generate the data sets listed in datasets.txt.
#
#   scripts/fetch-datasets.sh ID...      fetch/generate each ID into $DATA_DIR
#   scripts/fetch-datasets.sh --list     print the known IDs
#
# Environment:
#   DATA_DIR   where the volumes go (default: data)
#   ESSBENCH   the essbench binary used for generated sets (default: build/essbench)
#   DATASETS   the list to read (default: datasets.txt beside this script's parent)
#   FORCE=1    regenerate / re-download even if the file is already there
#
# Downloaded sets go to <file>.part, are checked against their sha512 and only
# then renamed, so an interrupted or corrupt download never leaves a file under
# the final name. A .nhdr carrying the spacing is written beside each download
# (the raw name only carries dims and type). Generated sets are written by
# `essbench gen`, which itself writes to a temporary name and renames.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
list="${DATASETS:-$root/datasets.txt}"
data_dir="${DATA_DIR:-data}"
essbench="${ESSBENCH:-build/essbench}"
force="${FORCE:-0}"

die() { echo "fetch-datasets: $*" >&2; exit 1; }

usage() {
    cat <<EOF
usage: scripts/fetch-datasets.sh [--list] ID...
  --list   print the data set IDs in $list
  ID       fetch (Open SciVis downloads, sha512-checked) or generate (essbench gen)
           into \${DATA_DIR:-data}
EOF
}

[ -r "$list" ] || die "cannot read the data set list $list"

# Data lines only: no comments, no blank lines.
entries() { grep -v -E '^[[:space:]]*(#|$)' "$list"; }

if [ $# -eq 0 ]; then usage >&2; exit 1; fi
case "$1" in
    -h|--help) usage; exit 0 ;;
    --list) entries | awk '{print $1}'; exit 0 ;;
esac

# The NRRD spelling of a voxel type named as in the file names.
nrrd_type() {
    case "$1" in
        uint8) echo uint8 ;; uint16) echo uint16 ;; int16) echo int16 ;;
        float32) echo float ;; float64) echo double ;;
        *) die "unknown voxel type '$1' in $list" ;;
    esac
}

write_nhdr() {   # file dims type spacing
    local file="$1" dims="$2" type="$3" spacing="$4"
    local stem="${file%.raw}" tmp
    tmp="$data_dir/.$stem.nhdr.part"
    {
        echo "NRRD0004"
        echo "type: $(nrrd_type "$type")"
        echo "dimension: 3"
        echo "sizes: ${dims//x/ }"
        echo "spacings: ${spacing//:/ }"
        echo "endian: little"
        echo "encoding: raw"
        echo "data file: $file"
    } > "$tmp"
    mv -f "$tmp" "$data_dir/$stem.nhdr"
}

part=""
cleanup() { if [ -n "$part" ]; then rm -f "$part"; fi; }
trap cleanup EXIT
trap 'exit 130' INT TERM

fetch_download() {   # id file dims type spacing url sha
    local id="$1" file="$2" dims="$3" type="$4" spacing="$5" url="$6" sha="$7"
    local dest="$data_dir/$file"
    if [ -e "$dest" ] && [ "$force" != 1 ]; then
        echo "$id: checking existing $dest" >&2
        if echo "$sha  $dest" | sha512sum -c --quiet --status; then
            write_nhdr "$file" "$dims" "$type" "$spacing"
            echo "$dest"
            return 0
        fi
        die "$id: $dest exists but its sha512 does not match (remove it or set FORCE=1)"
    fi
    command -v curl >/dev/null 2>&1 || die "$id: curl is not installed; download $url by hand to $dest"
    command -v sha512sum >/dev/null 2>&1 || die "$id: sha512sum is not installed"
    part="$dest.part"
    echo "$id: downloading $url" >&2
    if ! curl -fL --retry 3 --connect-timeout 20 -o "$part" "$url"; then
        rm -f "$part"; part=""
        die "$id: download of $url failed (no network here?); nothing was written"
    fi
    if ! echo "$sha  $part" | sha512sum -c --quiet --status; then
        rm -f "$part"; part=""
        die "$id: sha512 of the download does not match $list; removed it"
    fi
    mv -f "$part" "$dest"
    part=""
    write_nhdr "$file" "$dims" "$type" "$spacing"
    echo "$dest"
}

fetch_generated() {   # id file args...
    local id="$1" file="$2"
    shift 2
    local dest="$data_dir/$file"
    if [ -e "$dest" ] && [ -e "${dest%.raw}.nhdr" ] && [ "$force" != 1 ]; then
        echo "$dest"
        return 0
    fi
    [ -x "$essbench" ] || die "$id: $essbench not found or not executable (build it: make, or set ESSBENCH)"
    echo "$id: essbench $*" >&2
    local out
    out="$("$essbench" "$@" -o "$data_dir")" || die "$id: essbench $* failed"
    [ "$out" = "$dest" ] || die "$id: essbench wrote $out, but $list names $file"
    echo "$dest"
}

mkdir -p "$data_dir"
for id in "$@"; do
    line="$(entries | awk -v id="$id" '$1 == id' | head -n 1)"
    [ -n "$line" ] || die "unknown data set '$id' (see --list)"
    read -r _ file dims type spacing _ source <<< "$line"
    [ -n "${source:-}" ] || die "$id: malformed line in $list (want: id file dims type spacing tf source)"
    case "$source" in
        url=*)
            url="" sha=""
            for tok in $source; do
                case "$tok" in
                    url=*) url="${tok#url=}" ;;
                    sha512=*) sha="${tok#sha512=}" ;;
                esac
            done
            if [ -z "$url" ] || [ -z "$sha" ]; then die "$id: source needs url= and sha512="; fi
            fetch_download "$id" "$file" "$dims" "$type" "$spacing" "$url" "$sha"
            ;;
        "gen=essbench gen "*)
            # shellcheck disable=SC2086  # the arguments are words on purpose
            fetch_generated "$id" "$file" ${source#gen=essbench }
            ;;
        *) die "$id: unknown source '$source' (want url=... sha512=... or gen=essbench gen ...)" ;;
    esac
done

#!/usr/bin/env bash
# Every bad input of `essbench run`: its exit code, a one-line message naming
# the option, file or line at fault, and no output file left behind.
. "$(dirname "$0")/lib.bash"

head -c $((8 * 6 * 4)) /dev/urandom >"$T/v_8x6x4_uint8.raw"
V="$T/v_8x6x4_uint8.raw"
printf 'essbench-tf 1\n0 0 0 0 0\n255 1 1 1 0.5\n' >"$T/ok.tf"
OUTS=(--stats "$T/out.json" --fps-log "$T/out.csv" --image "$T/out.png" --size 16x16 --frames 2 --backend omp)
run_ok=(run --volume "$V" --tf "$T/ok.tf")

# The good case first: the same outputs appear.
"$ESS" "${run_ok[@]}" "${OUTS[@]}" >/dev/null 2>"$T/err" || { echo "FAIL: good run failed"; cat "$T/err"; exit 1; }
for f in out.json out.csv out.png; do [ -s "$T/$f" ] || { echo "FAIL: $f missing after a good run"; exit 1; }; done
[ -z "$(ls -A "$T" | grep '^\.')" ] || { echo "FAIL: temporary files left"; ls -A "$T"; exit 1; }
rm -f "$T"/out.*

# Exit 1: options malformed or out of range.
expect 1 "structure.*'octree'" -- "${run_ok[@]}" "${OUTS[@]}" --structure octree
expect 1 "backend.*'gpu'" -- "${run_ok[@]}" "${OUTS[@]}" --backend gpu
expect 1 "type.*'int8'" -- "${run_ok[@]}" "${OUTS[@]}" --type int8
expect 1 "dims.*'0x6x4'" -- "${run_ok[@]}" "${OUTS[@]}" --dims 0x6x4
expect 1 "dims.*'65537x1x1'" -- "${run_ok[@]}" "${OUTS[@]}" --dims 65537x1x1
expect 1 "dims.*'8x6'" -- "${run_ok[@]}" "${OUTS[@]}" --dims 8x6
expect 1 "dims" -- "${run_ok[@]}" "${OUTS[@]}" --dims 99999999999999999999x1x1
expect 1 "size.*'0x16'" -- "${run_ok[@]}" "${OUTS[@]}" --size 0x16
expect 1 "size.*'16385x16'" -- "${run_ok[@]}" "${OUTS[@]}" --size 16385x16
expect 1 "step.*'0'" -- "${run_ok[@]}" "${OUTS[@]}" --step 0
expect 1 "step.*'-1'" -- "${run_ok[@]}" "${OUTS[@]}" --step -1
expect 1 "step.*'half'" -- "${run_ok[@]}" "${OUTS[@]}" --step half
expect 1 "frames.*'x'" -- "${run_ok[@]}" "${OUTS[@]}" --frames x
expect 1 "elevation.*'91'" -- "${run_ok[@]}" "${OUTS[@]}" --elevation 91
expect 1 "ert.*'1.5'" -- "${run_ok[@]}" "${OUTS[@]}" --ert 1.5
expect 1 "threads.*'0'" -- "${run_ok[@]}" "${OUTS[@]}" --threads 0
expect 1 "image.*'$T/out.bmp'" -- "${run_ok[@]}" --image "$T/out.bmp"
expect 1 "unknown option '--bogus'" -- "${run_ok[@]}" --bogus
expect 1 "volume is required" -- run --tf "$T/ok.tf"
expect 1 "tf is required" -- run --volume "$V"
expect 1 "unknown command" -- frobnicate

# Exit 2: input files missing, unreadable, malformed or disagreeing.
expect 2 "$T/missing_8x6x4_uint8.raw" -- run --volume "$T/missing_8x6x4_uint8.raw" --tf "$T/ok.tf" "${OUTS[@]}"
expect 2 "$T/missing.tf" -- run --volume "$V" --tf "$T/missing.tf" "${OUTS[@]}"
expect 2 "192|size" -- run --volume "$V" --tf "$T/ok.tf" --dims 8x6x5 "${OUTS[@]}"
expect 2 "size" -- run --volume "$V" --tf "$T/ok.tf" --type uint16 "${OUTS[@]}"
head -c 100 /dev/zero >"$T/nodims.raw"
expect 2 "nodims.raw" -- run --volume "$T/nodims.raw" --tf "$T/ok.tf" "${OUTS[@]}"
printf 'NRRD0004\ntype: uint8\ndimension: 3\nsizes: 8 6 4\nencoding: gzip\ndata file: v_8x6x4_uint8.raw\n' >"$T/gz.nhdr"
expect 2 "encoding|gzip" -- run --volume "$T/gz.nhdr" --tf "$T/ok.tf" "${OUTS[@]}"
printf 'NRRD0004\ntype: uint16\ndimension: 3\nsizes: 4 6 4\nendian: big\nencoding: raw\ndata file: v_8x6x4_uint8.raw\n' >"$T/be.nhdr"
expect 2 "endian|big" -- run --volume "$T/be.nhdr" --tf "$T/ok.tf" "${OUTS[@]}"
printf 'essbench-tf 1\n0 0 0 0 0\n' >"$T/one.tf"
expect 2 "one.tf" -- run --volume "$V" --tf "$T/one.tf" "${OUTS[@]}"
printf 'essbench-tf 1\n0 0 0 0 0\n10 1 1 1 1\n5 1 1 1 1\n' >"$T/order.tf"
expect 2 "order.tf.*(line )?4|order.tf:4" -- run --volume "$V" --tf "$T/order.tf" "${OUTS[@]}"
printf 'essbench-tf 1\n0 0 0 0 0\n10 1 1.5 1 1\n' >"$T/range.tf"
expect 2 "range.tf" -- run --volume "$V" --tf "$T/range.tf" "${OUTS[@]}"
printf 'essbench-tf 1\n0 0 0 0 0\n10 1 nan 1 1\n' >"$T/nan.tf"
expect 2 "nan.tf" -- run --volume "$V" --tf "$T/nan.tf" "${OUTS[@]}"
printf '[{"Name": "x", "RGBPoints": [0, 1, 0, 0, 1, 0, 1, 0]' >"$T/bad.json"
expect 2 "bad.json" -- run --volume "$V" --tf "$T/bad.json" "${OUTS[@]}"
printf '[{"Name": "x", "RGBPoints": [0, 1, 0, 0, 1, 0, 1, 0]}]' >"$T/noalpha.json"
expect 2 "noalpha.json" -- run --volume "$V" --tf "$T/noalpha.json" "${OUTS[@]}"

# Exit 3: an explicit backend that cannot run is an error, never a fallback.
if ! "$ESS" backends 2>/dev/null | grep -q '^cuda: available'; then
    expect 3 "cuda" -- "${run_ok[@]}" --backend cuda --stats "$T/out.json"
fi

# Exit 4: a volume larger than the memory the process may map.
if [ -z "${ESSBENCH_SANITIZED:-}" ]; then
    truncate -s 4G "$T/big_2048x2048x1024_uint8.raw"
    ( ulimit -v 1000000; expect 4 "memory" -- run --volume "$T/big_2048x2048x1024_uint8.raw" --tf "$T/ok.tf" --backend omp "${OUTS[@]}"; exit $fails )
    fails=$((fails + $?))
fi
finish

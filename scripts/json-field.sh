#!/usr/bin/env bash
# json-field.sh FILE KEY: the value of the first member named KEY in one of
# essbench's own JSON files (one member per line), without needing python.
set -euo pipefail
grep -m1 "\"$2\":" "$1" | sed -e 's/^[^:]*: *//' -e 's/,$//' -e 's/^"//' -e 's/"$//'

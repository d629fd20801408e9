#!/usr/bin/env bash
# Installs the Debian packages essbench needs to build and test, when run as
# root; otherwise prints the exact command and fails if something is missing.
#   scripts/install-deps.sh          check, install what is missing (root)
#   scripts/install-deps.sh --check  only check (exit 1 if something is missing)
set -euo pipefail

packages=(build-essential pkg-config libpng-dev libopenexr-dev libcmocka-dev)
missing=()
for p in "${packages[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$p")
    fi
done
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "${1:-}" = "--check" ]; then
    echo "missing Debian packages: ${missing[*]}" >&2
    exit 1
fi
cmd="apt-get install -y --no-install-recommends ${missing[*]}"
if [ "$(id -u)" -ne 0 ]; then
    echo "essbench needs these Debian packages: ${missing[*]}" >&2
    echo "run as root:  apt-get update && $cmd" >&2
    exit 1
fi
echo "installing: ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
$cmd

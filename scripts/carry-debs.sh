#!/usr/bin/env bash
# Downloads (does not install) the .deb files that scripts/device-check.sh
# unpacks on a GPU machine without Debian packages: cmocka for the tests,
# libpng and OpenEXRCore for image outputs. Run on a Debian machine with apt.
# Also copies this machine's make into .carry/bin, which device-check.sh uses
# only where the GPU machine has no make of its own.
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p .carry/debs .carry/bin
cp "$(command -v make)" .carry/bin/make
cd .carry/debs
apt-get download libcmocka0 libcmocka-dev libpng16-16 libpng-dev libopenexr-3-1-30 libopenexr-dev
ls -1

#!/usr/bin/env bash
# `make firmware-tools`: installs the firmware toolchain and QEMU (debian-packages.txt) when
# one of them is missing. As root (CI) with apt-get: quietly, idempotently (nothing to do
# when all are there). Otherwise it prints the install command and exits 0; the QEMU test
# then skips with the same command (unless TENSEGRITY_REQUIRE_FIRMWARE=1, as in .ci/run).
set -euo pipefail
cd "$(dirname "$0")"
missing=()
command -v cc >/dev/null || missing+=(gcc libc6-dev)
command -v arm-none-eabi-gcc >/dev/null || missing+=(gcc-arm-none-eabi binutils-arm-none-eabi)
[ -e /usr/lib/arm-none-eabi/newlib/nano.specs ] || missing+=(libnewlib-arm-none-eabi)
command -v qemu-system-arm >/dev/null || missing+=(qemu-system-arm)
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
    echo "firmware tools missing (${missing[*]}): install them with" \
         "sudo apt-get install ${missing[*]}" >&2
    exit 0
fi
pinned=()
for p in "${missing[@]}"; do
    pinned+=("$(grep -E "^$p(=|$)" debian-packages.txt || echo "$p")")
done
export DEBIAN_FRONTEND=noninteractive
log=$(mktemp)
trap 'rm -f "$log"' EXIT
echo "firmware-tools: apt-get install ${pinned[*]}" >&2
apt-get update -qq >"$log" 2>&1 || { cat "$log" >&2; exit 1; }
if ! apt-get install -y -qq --no-install-recommends "${pinned[@]}" >"$log" 2>&1; then
    echo "firmware-tools: the tested versions are not on this mirror; installing its own" \
         "(${missing[*]})" >&2
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >"$log" 2>&1 \
        || { cat "$log" >&2; exit 1; }
fi

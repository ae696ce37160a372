#!/usr/bin/env bash
# Gets Debian's QEMU 7.2 (qemu-system-arm, for the netduinoplus2 = STM32F405 machine) without
# installing it: `apt-get download` the packages plus the libraries this machine lacks, and
# `dpkg -x` them into <repository>/target/qemu/. Idempotent: a second run only checks.
#
# Why not `apt-get install`: it would remove the machine's qemu-utils 10 (conflict with
# qemu-system-common < 8) and pull ~165 packages. Why 7.2 and not bookworm-backports' 10.0: 10.0
# segfaults as soon as firmware writes RCC_APB2RSTR (see shared/notes/stm32f4-qemu.md).
#
# Prints the path of the qemu-system-arm wrapper on success (exit 0). When QEMU cannot be had
# (no apt, no 7.x candidate, a download fails) it prints one line starting `SKIPPED` and exits 77,
# so callers can tell "cannot run here" from a failure.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
dest="$root/target/qemu"
wrapper="$dest/qemu-system-arm"

skip() {
    echo "SKIPPED QEMU fetch: $*"
    exit 77
}

if [[ -x "$wrapper" ]] && "$wrapper" --version >/dev/null 2>&1; then
    echo "$wrapper"
    exit 0
fi

command -v apt-get >/dev/null || skip "no apt-get on this machine"
command -v dpkg >/dev/null || skip "no dpkg on this machine"

# The newest 7.x version of a package that apt knows, or nothing.
version_7() {
    apt-cache madison "$1" 2>/dev/null | awk -F'|' '{gsub(/ /, "", $2); print $2}' |
        grep -E '^1:7\.' | head -n 1 || true
}

if [[ -z "$(version_7 qemu-system-arm)" ]]; then
    apt-get update -qq >/dev/null 2>&1 || skip "apt-get update failed"
fi
pkgs=()
for p in qemu-system-arm qemu-system-common qemu-system-data; do
    v="$(version_7 "$p")"
    [[ -n "$v" ]] || skip "no 7.x version of $p known to apt"
    pkgs+=("$p=$v")
done

# The libraries qemu-system-arm needs that this machine does not have: what a simulated install
# would add (names only; the qemu packages themselves are pinned above).
mapfile -t libs < <(apt-get -s install --no-install-recommends "${pkgs[@]}" 2>/dev/null |
    awk '$1 == "Inst" {print $2}' | grep -v '^qemu-system-' || true)

debs="$dest/debs"
rm -rf "$dest"
mkdir -p "$debs"
(cd "$debs" && apt-get download -qq "${pkgs[@]}" "${libs[@]}" >/dev/null 2>&1) ||
    { rm -rf "$dest"; skip "apt-get download failed"; }
for d in "$debs"/*.deb; do
    dpkg -x "$d" "$dest/root"
done
rm -rf "$debs"

# A wrapper so callers need not know the library and firmware paths.
cat >"$wrapper" <<'WRAP'
#!/bin/sh
# Runs the QEMU 7.2 that firmware/qemu/fetch.sh extracted beside this file.
d="$(cd "$(dirname "$0")" && pwd)/root"
LD_LIBRARY_PATH="$d/usr/lib/x86_64-linux-gnu:$d/lib/x86_64-linux-gnu${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" \
    exec "$d/usr/bin/qemu-system-arm" -L "$d/usr/share/qemu" "$@"
WRAP
chmod +x "$wrapper"
"$wrapper" --version >/dev/null 2>&1 || { rm -rf "$dest"; skip "the extracted qemu-system-arm does not run"; }
echo "$wrapper"

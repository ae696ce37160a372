#!/usr/bin/env bash
# Runs one FES session on the lab PC: builds the release binaries if they are missing or stale,
# then hands over to fes-launch (which starts, supervises and stops every process).
# Usage: ./launch.sh [--duration SECONDS] [--config FILE] [--out DIR] [--namespace NS] ...
#        ./launch.sh --board sim|qemu ...   (the pipeline over the serial link, see docs/board.md)
#        ./launch.sh --live [ADDR] ...      (also serve it to Foxglove, ws://127.0.0.1:8765; README)
#        ./launch.sh --help
# Paths given on the command line are relative to the current directory; without --config (or
# FES_CONFIG) the repository's config/default.toml is used, and recordings go to ./recordings.
# Exit status as fes-launch's: 0 ok, 1 the session ran and failed, 2 no session (also when this
# script cannot build or find what the session needs).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"

if ! command -v cargo >/dev/null 2>&1; then
    echo "launch.sh: cargo not found; install Rust from https://rustup.rs" >&2
    exit 2
fi
# cargo rebuilds only what changed; a fresh build takes a few minutes, a check a second.
cargo build --release --workspace --bins --quiet --manifest-path "$here/Cargo.toml" || {
    echo "launch.sh: the build failed; no session" >&2
    exit 2
}
target_dir="${CARGO_TARGET_DIR:-$here/target}"

args=("$@")
has_config=no
board=
prev=
for a in "$@"; do
    case "$a" in
        --config|--config=*) has_config=yes ;;
        --board=*) board="${a#--board=}" ;;
    esac
    [ "$prev" = --board ] && board="$a"
    prev="$a"
done
if [ "$has_config" = no ] && [ -z "${FES_CONFIG:-}" ]; then
    args=(--config "$here/config/default.toml" "${args[@]}")
fi
# --board qemu runs the real firmware: build it (its own workspace, thumbv7em target) and fetch
# QEMU 7.2 into target/qemu on first use, then tell fes-launch where both are.
if [ "$board" = qemu ]; then
    if ! rustup target list --installed 2>/dev/null | grep -q thumbv7em-none-eabihf; then
        echo "launch.sh: --board qemu needs the firmware target: rustup target add thumbv7em-none-eabihf" >&2
        exit 2
    fi
    # From inside firmware/: its .cargo/config.toml (target, linker script) is read from there.
    (cd "$here/firmware" && cargo build --release --quiet) || {
        echo "launch.sh: the firmware's build failed; no session" >&2
        exit 2
    }
    qemu="$("$here/firmware/qemu/fetch.sh" | tail -n 1)" || {
        echo "launch.sh: QEMU could not be had: $qemu" >&2
        exit 2
    }
    args+=(--qemu "$qemu" --firmware "$here/firmware/target/thumbv7em-none-eabihf/release/fes-firmware")
fi
exec "$target_dir/release/fes-launch" "${args[@]}"

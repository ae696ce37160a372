#!/usr/bin/env bash
# Runs one FES session on the lab PC: builds the release binaries if they are missing or stale,
# then hands over to fes-launch (which starts, supervises and stops every process).
# Usage: ./launch.sh [--duration SECONDS] [--config FILE] [--out DIR] [--namespace NS] ...
#        ./launch.sh --help
set -euo pipefail
cd "$(dirname "$0")"

if ! command -v cargo >/dev/null 2>&1; then
    echo "launch.sh: cargo not found; install Rust from https://rustup.rs" >&2
    exit 1
fi
# cargo rebuilds only what changed; a fresh build takes a few minutes, a check a second.
cargo build --release --workspace --bins --quiet
target_dir="${CARGO_TARGET_DIR:-target}"
exec "$target_dir/release/fes-launch" "$@"

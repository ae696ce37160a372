#!/usr/bin/env bash
# Runs one FES session on the lab PC: builds the release binaries if they are missing or stale,
# then hands over to fes-launch (which starts, supervises and stops every process).
# Usage: ./launch.sh [--duration SECONDS] [--config FILE] [--out DIR] [--namespace NS] ...
#        ./launch.sh --help
# Paths given on the command line are relative to the current directory; without --config the
# repository's config/default.toml is used, and recordings go to ./recordings.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"

if ! command -v cargo >/dev/null 2>&1; then
    echo "launch.sh: cargo not found; install Rust from https://rustup.rs" >&2
    exit 1
fi
# cargo rebuilds only what changed; a fresh build takes a few minutes, a check a second.
cargo build --release --workspace --bins --quiet --manifest-path "$here/Cargo.toml"
target_dir="${CARGO_TARGET_DIR:-$here/target}"

args=("$@")
has_config=no
for a in "$@"; do
    case "$a" in --config|--config=*) has_config=yes ;; esac
done
if [ "$has_config" = no ]; then
    args=(--config "$here/config/default.toml" "${args[@]}")
fi
exec "$target_dir/release/fes-launch" "${args[@]}"

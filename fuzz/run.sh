#!/usr/bin/env bash
# Runs every cargo-fuzz target in fuzz/fuzz_targets/ for FUZZ_SECONDS (default 30) each, seeded
# with its checked-in corpus in fuzz/corpus/<target>/ (read only: what a run finds goes to a
# temporary directory, removed at exit). Exits non-zero when a target fails (a crash, a failed
# assertion, a build error); its reproducer is left in fuzz/artifacts/<target>/.
# Without `cargo +nightly fuzz` it prints one line starting with SKIPPED and exits 0.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
seconds="${FUZZ_SECONDS:-30}"

if ! version="$(cargo +nightly fuzz --version 2>/dev/null)"; then
    echo "SKIPPED fuzz: 'cargo +nightly fuzz' is not available (needs the nightly toolchain and 'cargo install cargo-fuzz')"
    exit 0
fi

shopt -s nullglob
targets=("$here"/fuzz_targets/*.rs)
if [ "${#targets[@]}" -eq 0 ]; then
    echo "SKIPPED fuzz: no targets in $here/fuzz_targets"
    exit 0
fi

scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT

cd "$here"
echo "fuzz: $version, ${#targets[@]} target(s), ${seconds}s each"
failed=0
for path in "${targets[@]}"; do
    target="$(basename "$path" .rs)"
    corpus="$here/corpus/$target"
    mkdir -p "$scratch/$target"
    seeds=()
    [ -d "$corpus" ] && seeds=("$corpus")
    log="$scratch/$target.log"
    if cargo +nightly fuzz run "$target" "$scratch/$target" "${seeds[@]}" -- \
        -max_total_time="$seconds" >"$log" 2>&1; then
        # libFuzzer's closing line: "Done N runs in S second(s)".
        echo "fuzz $target: ok, $(grep -o 'Done [0-9]* runs in [0-9]* second(s)' "$log" | tail -1)"
    else
        failed=1
        echo "fuzz $target: FAILED (last lines of its log below; reproducer in fuzz/artifacts/$target/)"
        tail -n 40 "$log"
    fi
done
exit "$failed"

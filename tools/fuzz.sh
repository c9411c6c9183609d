#!/usr/bin/env bash
# Runs every cargo-fuzz target in fuzz/ for a bounded time and prints a table
# of executions and crashes. Usage: tools/fuzz.sh SECONDS [TARGET ...]
#
# cargo fuzz needs nightly-only rustc flags (-Zsanitizer=address); the
# toolchain here is stable, so RUSTC_BOOTSTRAP=1 unlocks them for this build
# only (the fuzz crate is outside the workspace and has its own target dir).
# Crashing inputs land in fuzz/artifacts/TARGET/; replay one with
#   RUSTC_BOOTSTRAP=1 cargo fuzz run -O TARGET fuzz/artifacts/TARGET/crash-...
set -euo pipefail

seconds=${1:?usage: tools/fuzz.sh SECONDS [TARGET ...]}
shift
root=$(cd "$(dirname "$0")/.." && pwd)
export PATH="$root/.deps/cargo/bin:$PATH"
export RUSTC_BOOTSTRAP=1
export CARGO_TARGET_DIR="$root/target/fuzz"
cd "$root/fuzz"

targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    mapfile -t targets < <(cargo fuzz list)
fi

# The shipped configs seed the config target's corpus.
mkdir -p corpus/config
cp -n "$root"/deploy/*.toml corpus/config/ 2>/dev/null || true

cargo fuzz build -O

logs=$(mktemp -d)
trap 'rm -rf "$logs"' EXIT
failed=0
printf '%-18s %12s %10s %8s\n' target executions exec/s crashes
for t in "${targets[@]}"; do
    before=$(find "artifacts/$t" -name 'crash-*' 2>/dev/null | wc -l)
    status=0
    cargo fuzz run -O "$t" -- -max_total_time="$seconds" -print_final_stats=1 \
        >"$logs/$t.log" 2>&1 || status=$?
    after=$(find "artifacts/$t" -name 'crash-*' 2>/dev/null | wc -l)
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$logs/$t.log" | tail -1)
    rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$logs/$t.log" | tail -1)
    printf '%-18s %12s %10s %8s\n' "$t" "${execs:-?}" "${rate:-?}" "$((after - before))"
    if [ "$status" -ne 0 ]; then
        failed=1
        echo "  $t failed (exit $status); the panic:" >&2
        grep -A3 -m1 'panicked at' "$logs/$t.log" >&2 || tail -20 "$logs/$t.log" >&2
    fi
done
exit $failed

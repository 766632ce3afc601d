#!/usr/bin/env bash
# Runs every cargo-fuzz target in fuzz/fuzz_targets for SECONDS each (default 10), or, with
# `--runs N`, for N executions each (the long campaign: `scripts/fuzz.sh --runs 10000000`), and
# prints one line per target with the executions, the time and the rate libFuzzer reported.
# Either form may name targets to run only those (`scripts/fuzz.sh 600 eds_reader`: one target
# for ten minutes).
#
# cargo fuzz needs nightly compiler features (sanitizers, -Z flags). CI machines may have only
# the stable toolchain and nothing can be downloaded, so RUSTC_BOOTSTRAP=1 unlocks those
# features on stable. Targets are discovered with `cargo fuzz list`, so a new file in
# fuzz/fuzz_targets (plus its [[bin]] entry in fuzz/Cargo.toml) is picked up automatically.
#
# Exit status: non-zero if cargo-fuzz cannot be installed, a target fails to build, or any
# target finds a crash (its reproducer is left in fuzz/artifacts/TARGET/).
#
# Seed corpora live in fuzz/seeds/TARGET/ (committed; tests/fuzz_seeds.rs runs the bodies of
# every target over them on stable); what libFuzzer finds goes to
# fuzz/corpus/TARGET/, which .gitignore keeps out of the repository.
#
# Env: URCAN_FUZZ_SANITIZER (default address) is passed to `cargo fuzz -s`: `none` runs the
# long campaign 2-3x faster. urcan has no unsafe code on the paths the targets reach, so what
# remains to find there is a panic, an overflow or a failed assertion (debug assertions stay
# on), which libFuzzer catches without a sanitizer.
set -euo pipefail
SANITIZER=${URCAN_FUZZ_SANITIZER:-address}

usage() {
    echo "usage: $0 [SECONDS [TARGET...]] | --runs N [TARGET...]   (whole seconds per target," >&2
    echo "       default 10; or N executions per target; optionally only the named targets)" >&2
    exit 2
}
RUNS=
SECONDS_PER_TARGET=10
ONLY=()
if [ "${1:-}" = --runs ]; then
    RUNS="${2:-}"
    [[ "$RUNS" =~ ^[0-9]+$ ]] && [ "$RUNS" -ge 1 ] || usage
    shift 2
    ONLY=("$@")
elif [ $# -gt 0 ]; then
    SECONDS_PER_TARGET="$1"
    [[ "$SECONDS_PER_TARGET" =~ ^[0-9]+$ ]] && [ "$SECONDS_PER_TARGET" -ge 1 ] || usage
    shift
    ONLY=("$@")
fi

cd "$(dirname "$0")/.."

if ! cargo fuzz --version >/dev/null 2>&1; then
    echo "fuzz.sh: installing cargo-fuzz (takes a few minutes)..." >&2
    cargo install cargo-fuzz --locked
fi

# Prefer an explicit stable toolchain when rustup is present, so the result does not depend
# on which toolchain happens to be the default; plain cargo otherwise.
TOOLCHAIN=()
if command -v rustup >/dev/null 2>&1 && rustup toolchain list | grep -q '^stable'; then
    TOOLCHAIN=(+stable)
fi
export RUSTC_BOOTSTRAP=1

cd fuzz
mapfile -t TARGETS < <(cargo "${TOOLCHAIN[@]}" fuzz list)
if [ "${#TARGETS[@]}" -eq 0 ]; then
    echo "fuzz.sh: no fuzz targets found in fuzz/fuzz_targets" >&2
    exit 1
fi

if [ "${#ONLY[@]}" -gt 0 ]; then
    for t in "${ONLY[@]}"; do
        printf '%s\n' "${TARGETS[@]}" | grep -qx "$t" || { echo "fuzz.sh: no target '$t'" >&2; exit 2; }
    done
    TARGETS=("${ONLY[@]}")
fi

failed=()
summary=()
for target in "${TARGETS[@]}"; do
    # New inputs go to corpus/TARGET (git-ignored); the committed seeds in seeds/TARGET, if
    # any, are read as a second corpus and never written to.
    corpora=("corpus/$target")
    mkdir -p "corpus/$target"
    if [ -d "seeds/$target" ]; then
        corpora+=("seeds/$target")
    fi
    if [ -n "$RUNS" ]; then
        limit=(-runs="$RUNS")
        echo "=== fuzzing $target for $RUNS executions (corpora: ${corpora[*]}) ==="
    else
        limit=(-max_total_time="$SECONDS_PER_TARGET")
        echo "=== fuzzing $target for ${SECONDS_PER_TARGET}s (corpora: ${corpora[*]}) ==="
    fi
    # bus_peers runs each input for a fixed 10 ms of bus time, so a longer input only packs
    # more events into it: left to grow (libFuzzer's default), inputs reached 2 KB and the
    # rate halved. 600 bytes is 54 events, one per 185 us on average.
    extra=()
    if [ "$target" = bus_peers ]; then
        extra=(-max_len=600)
    fi
    log=$(mktemp "${TMPDIR:-/tmp}/urcan-fuzz-$target.XXXXXX")
    # -print_final_stats: libFuzzer's own count of executions and time, for the summary.
    if cargo "${TOOLCHAIN[@]}" fuzz run -s "$SANITIZER" "$target" "${corpora[@]}" -- "${limit[@]}" "${extra[@]}" -print_final_stats=1 2>&1 | tee "$log" >&2; then
        echo "=== $target: no crash ==="
        runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
        secs=$(sed -n 's/^Done [0-9]* runs in \([0-9]*\) second.*/\1/p' "$log" | tail -1)
        rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
        summary+=("$target: ${runs:-?} executions in ${secs:-?} s (${rate:-?}/s), no crash")
    else
        echo "=== $target: FAILED (see fuzz/artifacts/$target/) ===" >&2
        failed+=("$target")
    fi
    rm -f "$log"
done

printf '%s\n' "${summary[@]}"

if [ "${#failed[@]}" -gt 0 ]; then
    echo "fuzz.sh: ${#failed[@]} of ${#TARGETS[@]} target(s) failed: ${failed[*]}" >&2
    exit 1
fi
if [ -n "$RUNS" ]; then
    echo "fuzz.sh: ${#TARGETS[@]} target(s) ran $RUNS executions each without a crash"
else
    echo "fuzz.sh: ${#TARGETS[@]} target(s) ran ${SECONDS_PER_TARGET}s each without a crash"
fi

#!/usr/bin/env bash
# Runs every cargo-fuzz target in fuzz/fuzz_targets for SECONDS each (default 10).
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
# the targets that have them over them on stable); what libFuzzer finds goes to
# fuzz/corpus/TARGET/, which .gitignore keeps out of the repository.
set -euo pipefail

SECONDS_PER_TARGET="${1:-10}"
if ! [[ "$SECONDS_PER_TARGET" =~ ^[0-9]+$ ]] || [ "$SECONDS_PER_TARGET" -lt 1 ]; then
    echo "usage: $0 [SECONDS]   (whole seconds per target, default 10)" >&2
    exit 2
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

failed=()
for target in "${TARGETS[@]}"; do
    # New inputs go to corpus/TARGET (git-ignored); the committed seeds in seeds/TARGET, if
    # any, are read as a second corpus and never written to.
    corpora=("corpus/$target")
    mkdir -p "corpus/$target"
    if [ -d "seeds/$target" ]; then
        corpora+=("seeds/$target")
    fi
    echo "=== fuzzing $target for ${SECONDS_PER_TARGET}s (corpora: ${corpora[*]}) ==="
    if cargo "${TOOLCHAIN[@]}" fuzz run "$target" "${corpora[@]}" -- -max_total_time="$SECONDS_PER_TARGET"; then
        echo "=== $target: no crash ==="
    else
        echo "=== $target: FAILED (see fuzz/artifacts/$target/) ===" >&2
        failed+=("$target")
    fi
done

if [ "${#failed[@]}" -gt 0 ]; then
    echo "fuzz.sh: ${#failed[@]} of ${#TARGETS[@]} target(s) failed: ${failed[*]}" >&2
    exit 1
fi
echo "fuzz.sh: ${#TARGETS[@]} target(s) ran ${SECONDS_PER_TARGET}s each without a crash"

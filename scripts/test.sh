#!/usr/bin/env bash
# urcan's test command (README): everything CI runs, in order. Fails on the first failure.
#   1. scripts/deps.sh      Debian/PyPI packages and the vcan guest kernel, idempotently
#   2. cargo fmt --check, cargo clippy --all-targets -D warnings, cargo doc --no-deps without warnings
#   2b. cargo build --no-default-features --lib: the core builds without tokio, socketcan, clap
#       and plotters (and none of them is in its dependency graph)
#   3. cargo test           unit, integration and property tests (in-process, deterministic)
#   4. scripts/vcan-tests.sh   tests on a real kernel vcan (host, or a qemu guest) incl. can-utils,
#                           python-canopen and cantools; fails if none ran
#   5. scripts/soak.sh --pace bus 60   a minute of the soak (scripts/soak.sh alone: 30 min, wall clock)
#   6. scripts/fuzz.sh      every cargo-fuzz target for a bounded time (URCAN_FUZZ_SECONDS, default 10)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

step() { printf '\n=== %s ===\n' "$*"; }

step "dependencies"
scripts/deps.sh
export PATH="$PWD/.cache/venv/bin:$PATH"

step "cargo fmt --check"
cargo fmt --check

step "cargo clippy --all-targets -- -D warnings"
cargo clippy --all-targets -- -D warnings

step "cargo doc --no-deps (RUSTDOCFLAGS=-D warnings)"
RUSTDOCFLAGS="-D warnings" cargo doc --no-deps

step "cargo build --no-default-features --lib (the core without tokio, socketcan, clap, plotters)"
cargo build --no-default-features --lib
if cargo tree --no-default-features -e normal --prefix none |
    grep -E '^(tokio|socketcan|clap|plotters|indicatif|ratatui|crossterm) '; then
    echo "the core's dependency graph has the crates above; they belong behind features" >&2
    exit 1
fi

step "cargo test"
cargo test

step "vcan tests (real SocketCAN)"
scripts/vcan-tests.sh

step "soak (60 s on vcan, bus-paced, 1 % frame loss, jogging over the control socket)"
scripts/soak.sh --pace bus 60

step "fuzz (bounded)"
scripts/fuzz.sh "${URCAN_FUZZ_SECONDS:-10}"

step "all tests passed"

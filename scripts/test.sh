#!/usr/bin/env bash
# The project's test command (minimal version; the main branch owns the real one).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
scripts/deps.sh
export PATH="$PWD/.cache/venv/bin:$PATH"
cargo fmt --check
cargo clippy --all-targets -- -D warnings
cargo test
scripts/vcan-tests.sh

#!/usr/bin/env bash
# vcan-run.sh TEST_EXE... — the inside half of scripts/vcan-tests.sh: runs in the environment
# that has vcan (the host, or the qemu guest via scripts/vcan-guest.sh), from the repository root.
# Runs each libtest executable with --ignored --test-threads=1, then every tests/python/*.py
# with python3, keeps going after a failure, and exits non-zero if anything failed.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.." || exit 1

iface=${URCAN_VCAN:-vcan0}
if ! ip link show "$iface" >/dev/null 2>&1; then
    echo "vcan-run: interface $iface does not exist here" >&2
    exit 1
fi

rc=0
for exe in "$@"; do
    echo "== vcan-run: ${exe##*/}"
    "$exe" --ignored --test-threads=1 || rc=1
done

shopt -s nullglob
for py in tests/python/*.py; do
    echo "== vcan-run: python3 $py"
    if python3 "$py"; then
        echo "python check: $py ok"
    else
        echo "python check: $py FAILED"
        rc=1
    fi
done
exit "$rc"

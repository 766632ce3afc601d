#!/usr/bin/env bash
# vcan-tests.sh — build and run urcan's tests that need a real SocketCAN vcan interface, plus the
# Python interoperability checks; called by scripts/test.sh. Fails if no vcan test ran.
#
# Convention for every test that needs vcan:
#   - it lives in tests/vcan_*.rs (an integration-test target whose name starts with "vcan"),
#     with #![cfg(target_os = "linux")] at the top;
#   - each test is marked #[ignore = "needs vcan: run by scripts/vcan-tests.sh"], so a plain
#     `cargo test` skips it; this script runs them with --ignored --test-threads=1;
#   - it reads the interface name from env URCAN_VCAN (default "vcan0"); a test that wants a
#     second, separate bus reads URCAN_VCAN2 (default "vcan1"). Both are up when it runs;
#   - it may spawn can-utils (candump, cansend, ...) and python3 (the venv from scripts/deps.sh,
#     with python-can, canopen, cantools, is first on PATH); it writes only under $TMPDIR,
#     because in the guest the host's filesystem is read-only;
#   - every wait has a timeout: under emulation a SYNC->reply round trip is ~0.2 ms median,
#     ~0.5 ms p99, and a process start can take a second.
# Python checks: tests/python/*.py, each run as `python3 FILE` in the same environment; exit 0 = pass.
# They find the urcan binary in $URCAN_BIN (the release binary built with the vcan tests); helpers
# shared by them live in tests/python/lib/ (not run as checks).
#
# Where they run: on the host if its kernel has vcan (after scripts/vcan-up.sh), else inside the
# qemu guest of scripts/vcan-guest.sh (one boot for everything). URCAN_VCAN_MODE=host|guest forces
# one. Extra arguments are passed to `cargo test --no-run` (e.g. --features ...).
set -euo pipefail
# shellcheck source=scripts/lib.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
cd "$URCAN_ROOT"

"$URCAN_ROOT/scripts/deps.sh"
export PATH="$URCAN_VENV/bin:$PATH"

mode=$(urcan_vcan_mode)
log=$(mktemp "${TMPDIR:-/tmp}/urcan-vcan-tests.XXXXXX")
trap 'rm -f "$log" "$log.json"' EXIT

# --- build: the test executables of integration-test targets named vcan* ---------------------
cargo test --release --no-run --test 'vcan*' --message-format=json-render-diagnostics "$@" >"$log.json"
# One pass over Cargo's messages: the vcan* test executables ("test PATH") and the urcan binary
# it built for them ("bin PATH", CARGO_BIN_EXE_urcan), which the Python checks spawn too, through
# URCAN_BIN (tests/python/lib/urcan_proc.py).
mapfile -t built < <(python3 - "$log.json" <<'PY'
import json, sys
for line in open(sys.argv[1]):
    try:
        m = json.loads(line)
    except ValueError:
        continue
    t = m.get("target") or {}
    if m.get("reason") != "compiler-artifact" or not m.get("executable"):
        continue
    if t.get("kind") == ["test"] and t.get("name", "").startswith("vcan"):
        print("test", m["executable"])
    elif t.get("kind") == ["bin"] and t.get("name") == "urcan":
        print("bin", m["executable"])
PY
)
exes=()
URCAN_BIN=
for b in "${built[@]}"; do
    case $b in
        "test "*) exes+=("${b#test }") ;;
        "bin "*) URCAN_BIN=${b#bin } ;;
    esac
done
[ ${#exes[@]} -ge 1 ] || urcan_die "no tests/vcan_*.rs test executables were built"
[ -n "$URCAN_BIN" ] && [ -x "$URCAN_BIN" ] || urcan_die "cargo did not report the urcan binary it built"
export URCAN_BIN
urcan_log "${#exes[@]} vcan test executable(s); running them on the $mode"

# --- run ---------------------------------------------------------------------------------------
runner=()
if [ "$mode" = guest ]; then
    runner=("$URCAN_ROOT/scripts/vcan-guest.sh")
    # The whole suite takes ~7 min in the guest on a quiet 2-core host and over 10 min at host
    # load 8 (measured 2026-12-16: the Rust tests alone took 503 s, then the 600 s default of
    # vcan-guest.sh killed the guest in the Python checks). A hung test is caught by its own
    # timeouts long before this; the guest's limit only has to outlast a slow machine.
    export URCAN_GUEST_TIMEOUT=${URCAN_GUEST_TIMEOUT:-2700}
fi
set +e
"${runner[@]}" "$URCAN_ROOT/scripts/vcan-run.sh" "${exes[@]}" 2>&1 | tee "$log"
rc=${PIPESTATUS[0]}
set -e

# --- judge: every executable reported, nothing failed, at least one test passed ---------------
read -r results passed failed < <(awk '
    /^test result: / {
        n++
        for (i = 1; i <= NF; i++) {
            if ($(i) ~ /^passed;?$/) p += $(i - 1)
            if ($(i) ~ /^failed;?$/) f += $(i - 1)
        }
    }
    END { print n + 0, p + 0, f + 0 }' "$log")
py_ok=$(grep -c '^python check: .* ok$' "$log" || true)
py_failed=$(grep -c '^python check: .* FAILED$' "$log" || true)

if [ "$failed" = 0 ]; then
    echo "vcan tests: $passed passed ($mode)"
else
    echo "vcan tests: $passed passed, $failed failed ($mode)"
fi
[ "$py_ok$py_failed" = 00 ] || echo "vcan python checks: $py_ok passed, $py_failed failed"
problems=()
[ "$rc" = 0 ] || problems+=("the run exited with status $rc")
[ "$failed" = 0 ] || problems+=("$failed test(s) failed")
[ "$py_failed" = 0 ] || problems+=("$py_failed python check(s) failed")
[ "$results" -ge ${#exes[@]} ] || problems+=("only $results of ${#exes[@]} test executables reported a result")
[ "$passed" -ge 1 ] || problems+=("no vcan test passed (zero ran)")
if [ ${#problems[@]} -gt 0 ]; then
    printf 'vcan-tests.sh: FAILED: %s\n' "${problems[@]}" >&2
    exit 1
fi

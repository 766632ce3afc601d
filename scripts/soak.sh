#!/usr/bin/env bash
# soak.sh [SECONDS] — a long run of `urcan emulate` + `urcan run` on vcan: the
# bridge drives the six emulated drives, each of which loses 1 % of the frames it sends, while a
# jog pattern runs over the control socket (Cartesian ±x/±z and every joint both ways, renewed
# every 50 ms). Default 1800 s (30 min), on the wall clock. scripts/test.sh runs 60 s of it
# bus-paced (`--pace bus`: cycles held, never missed, on a slow CI machine), judging faults.
#
# Reports (one JSON line on stdout, a summary on stderr): missed cycles (SYNCs without every
# TPDO1), TPDOs missing, the fault if any, the largest |q_ref - q| per joint seen at 50 Hz, the
# bridge's RSS after a 60 s warm-up and at the end (growth: goal 0), the bridge's CPU (% of one
# core and µs per cycle), SYNC jitter and compute time.
#
# The config is config/ur5.toml on a host with vcan, config/ur5-250hz.toml in the qemu guest
# (TCG emulation, see docs/architecture.md), in both cases with bus.missed_tpdo_limit = 10:
# with 1 % of TPDOs lost, three in a row (the shipped limit) happen about once per 10^6
# node-cycles, several times in 30 min, and would end the soak by design rather than measure it.
# Exit status: 0 when the run ended stopped without a fault.
#
# Env: URCAN_VCAN (default vcan0), URCAN_VCAN_MODE=host|guest (default: host if it has vcan).
set -euo pipefail
# shellcheck source=scripts/lib.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
cd "$URCAN_ROOT"

pace=wall
if [ "${1:-}" = --pace ]; then
    pace=${2:-}
    shift 2
fi
seconds=${1:-1800}
if ! [[ "$seconds" =~ ^[0-9]+$ ]] || [ "$seconds" -lt 20 ] || ! [[ "$pace" =~ ^(wall|bus)$ ]]; then
    echo "usage: $0 [--pace wall|bus] [SECONDS]   (whole seconds, at least 20; default 1800;" >&2
    echo "       the RSS warm-up is 60 s, or half of a shorter soak)" >&2
    exit 2
fi
export URCAN_SOAK_PACE=$pace

"$URCAN_ROOT/scripts/deps.sh"
export PATH="$URCAN_VENV/bin:$PATH"
cargo build --release --bin urcan
bin=${CARGO_TARGET_DIR:-$URCAN_ROOT/target}/release/urcan

mode=$(urcan_vcan_mode)
base=config/ur5.toml
[ "$mode" = guest ] && base=config/ur5-250hz.toml
cfgdir=$(mktemp -d "${TMPDIR:-/tmp}/urcan-soak-cfg.XXXXXX")
trap 'rm -rf "$cfgdir"' EXIT
# The same config with the longer TPDO limit (a [bus] key the base file already sets is
# replaced; otherwise it is added to the [bus] table, or a [bus] table is added).
python3 - "$base" "$cfgdir/soak.toml" "$mode" <<'PY'
import re, sys
src = open(sys.argv[1]).read()
# In the guest, heartbeats time out after 6 periods (as in tests/vcan_bridge.rs): whole-guest
# stalls of 140-380 ms were measured on a loaded host, longer than the shipped 3 periods.
extra = {"missed_tpdo_limit": "10"}
if sys.argv[3] == "guest":
    extra["heartbeat_timeout_factor"] = "6.0"
for key, value in extra.items():
    if re.search(rf"^{key}\s*=", src, re.M):
        src = re.sub(rf"^{key}\s*=.*$", f"{key} = {value}", src, flags=re.M)
    elif re.search(r"^\[bus\]\s*$", src, re.M):
        src = re.sub(r"^\[bus\]\s*$", f"[bus]\n{key} = {value}", src, count=1, flags=re.M)
    else:
        src += f"\n[bus]\n{key} = {value}\n"
open(sys.argv[2], "w").write(src)
PY
urcan_log "soak for $seconds s on the $mode, $pace-paced ($base, missed_tpdo_limit 10, 1 % frame loss)"

runner=()
if [ "$mode" = guest ]; then
    export URCAN_GUEST_TIMEOUT=$((seconds + 900))
    export URCAN_GUEST_KEEP=$cfgdir
    runner=("$URCAN_ROOT/scripts/vcan-guest.sh")
fi
"${runner[@]}" python3 "$URCAN_ROOT/scripts/soak.py" "$seconds" "$cfgdir/soak.toml" "$bin"

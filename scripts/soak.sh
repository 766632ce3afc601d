#!/usr/bin/env bash
# soak.sh [SECONDS] — a long run of `urcan emulate` + `urcan run` on vcan (issue 14, Build 8): the
# bridge drives the six emulated drives, each of which loses 1 % of the frames it sends, while a
# jog pattern runs over the control socket (Cartesian ±x/±z and every joint both ways, renewed
# every 50 ms). Default 1800 s (30 min). Not part of CI (scripts/test.sh does not run it).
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

seconds=${1:-1800}
if ! [[ "$seconds" =~ ^[0-9]+$ ]] || [ "$seconds" -lt 70 ]; then
    echo "usage: $0 [SECONDS]   (whole seconds, at least 70: the warm-up is 60 s; default 1800)" >&2
    exit 2
fi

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
python3 - "$base" "$cfgdir/soak.toml" <<'PY'
import re, sys
src = open(sys.argv[1]).read()
if re.search(r"^missed_tpdo_limit\s*=", src, re.M):
    src = re.sub(r"^missed_tpdo_limit\s*=.*$", "missed_tpdo_limit = 10", src, flags=re.M)
elif re.search(r"^\[bus\]\s*$", src, re.M):
    src = re.sub(r"^\[bus\]\s*$", "[bus]\nmissed_tpdo_limit = 10", src, count=1, flags=re.M)
else:
    src += "\n[bus]\nmissed_tpdo_limit = 10\n"
open(sys.argv[2], "w").write(src)
PY
urcan_log "soak for $seconds s on the $mode ($base, missed_tpdo_limit 10, 1 % frame loss)"

runner=()
if [ "$mode" = guest ]; then
    export URCAN_GUEST_TIMEOUT=$((seconds + 300))
    export URCAN_GUEST_KEEP=$cfgdir
    runner=("$URCAN_ROOT/scripts/vcan-guest.sh")
fi
"${runner[@]}" python3 "$URCAN_ROOT/scripts/soak.py" "$seconds" "$cfgdir/soak.toml" "$bin"

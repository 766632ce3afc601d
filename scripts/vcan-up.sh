#!/usr/bin/env bash
# vcan-up.sh — on a Linux host whose kernel has CAN: load vcan (and can-raw) and create and bring up
# vcan0 and vcan1 if they are missing or down. Idempotent; needs root (or sudo) only for what it
# changes. Fails (non-zero, with the reason) where the kernel has no vcan; scripts/vcan-guest.sh is
# the way to get one there. Env: URCAN_VCAN_IFACES (default "vcan0 vcan1").
set -euo pipefail
# shellcheck source=scripts/lib.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

ifaces=${URCAN_VCAN_IFACES:-vcan0 vcan1}
command -v ip >/dev/null 2>&1 || urcan_die "no 'ip' command (install iproute2)"

if command -v modprobe >/dev/null 2>&1; then
    for m in vcan can_raw; do
        [ -d "/sys/module/$m" ] || urcan_as_root modprobe "$m" 2>/dev/null ||
            urcan_log "modprobe $m failed (maybe built in, maybe absent)"
    done
fi

for i in $ifaces; do
    if ! ip link show "$i" >/dev/null 2>&1; then
        urcan_as_root ip link add dev "$i" type vcan ||
            urcan_die "cannot create $i: this kernel has no vcan (use scripts/vcan-guest.sh)"
    fi
    if ! ip link show "$i" | head -n1 | grep -q '[<,]UP[,>]'; then
        urcan_as_root ip link set "$i" up || urcan_die "cannot bring $i up"
    fi
done

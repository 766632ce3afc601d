#!/usr/bin/env bash
# vcan-guest.sh CMD [ARGS...] — run CMD in a qemu guest whose kernel has CAN, with vcan0 and vcan1
# up, for hosts whose own kernel has no CONFIG_CAN. Exits with CMD's exit status.
#
# The guest (Debian's kernel, pure TCG emulation) sees the host's root read-only over 9p and
# chroots into it, so host-built binaries, can-utils and the project's Python venv run unchanged.
# CMD runs in the current directory with the current environment (PATH, HOME, URCAN_VCAN, ...;
# TMPDIR is set to /tmp, a tmpfs in the guest, and URCAN_IN_GUEST=1). The host's /tmp is hidden by
# the guest's own, except the current directory, the repository, CARGO_TARGET_DIR and the
# directories in URCAN_GUEST_KEEP (colon-separated), which are carried over read-only.
# Nothing the guest writes reaches the host except CMD's stdout and stderr, which are streamed to
# this script's stdout and stderr; kernel/console output goes to a log file
# (.cache/guest/last-console.log) that is printed when the guest itself fails.
# The guest's clock is the TSC (tsc=reliable clocksource=tsc): under TCG the kernel otherwise
# picks the HPET, and every clock read becomes a trapped MMIO access (measured: a Python
# time.monotonic() loop 2.4 µs per call on hpet, 1.1 µs on tsc; the bridge's and emulator's
# system time fell 3-4x).
#
# Env: URCAN_GUEST_TIMEOUT  seconds before the guest is killed (default 600)
#      URCAN_GUEST_MEM      guest memory in MiB (default 2048)
#      URCAN_GUEST_SMP      guest CPUs (default: the host's, at most 4)
#      URCAN_GUEST_VERBOSE  1: print boot timing to stderr
#      URCAN_GUEST_APPEND   extra kernel command line (e.g. "initcall_debug ignore_loglevel")
# Exit status: CMD's; 125 when the guest failed (did not boot, modules did not load, timed out,
# no exit status came back).
set -euo pipefail
# shellcheck source=scripts/lib.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

[ $# -ge 1 ] || { echo "usage: ${0##*/} CMD [ARGS...]" >&2; exit 2; }
timeout_s=${URCAN_GUEST_TIMEOUT:-600}
mem=${URCAN_GUEST_MEM:-2048}
smp=${URCAN_GUEST_SMP:-$(n=$(nproc); [ "$n" -gt 4 ] && n=4; echo "$n")}
gdir=$URCAN_CACHE_DIR/guest

guest_fail() {
    printf 'vcan-guest: GUEST FAILURE: %s\n' "$*" >&2
    exit 125
}

command -v qemu-system-x86_64 >/dev/null 2>&1 ||
    guest_fail "qemu-system-x86_64 not found (run scripts/deps.sh)"
"$URCAN_ROOT/scripts/guest/build.sh" || guest_fail "could not build the guest kernel/initramfs"

case $(pwd -P)/ in
    /run/* | /dev/* | /proc/* | /sys/*)
        urcan_log "warning: $(pwd -P) is hidden in the guest by its own /run, /dev, /proc or /sys" ;;
esac

work=$(mktemp -d "${TMPDIR:-/tmp}/urcan-guest.XXXXXX")
out=$work/out
mkdir "$out"
qpid=
tails=()
# shellcheck disable=SC2317 # called by the trap
cleanup() {
    if [ -n "$qpid" ]; then kill "$qpid" 2>/dev/null || true; fi
    for t in "${tails[@]}"; do kill "$t" 2>/dev/null || true; done
    rm -rf "$work"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

# The command, with this shell's environment, as a bash script the guest runs.
{
    echo '#!/bin/bash'
    while IFS= read -r name; do
        case $name in
            PWD | OLDPWD | SHLVL | _ | BASH* | SHELLOPTS | PPID | UID | EUID | HOSTNAME | TMPDIR | \
                TERM | TERMCAP | DISPLAY | SSH_* | XDG_RUNTIME_DIR | DBUS_* | LS_COLORS) continue ;;
        esac
        printf 'export %s=%q\n' "$name" "${!name}"
    done < <(compgen -e)
    echo 'export TMPDIR=/tmp URCAN_IN_GUEST=1'
    printf 'cd -- %q || { echo "vcan-guest: the working directory %s is not visible in the guest" >&2; exit 125; }\n' \
        "$PWD" "$PWD"
    printf 'exec'
    printf ' %q' "$@"
    echo
} >"$out/cmd.sh"
# Directories under the host's /tmp that must stay visible over the guest's tmpfs /tmp.
keep=("$(pwd -P)" "$URCAN_ROOT" "${CARGO_TARGET_DIR:-}" "$URCAN_CACHE_DIR")
IFS=: read -r -a extra <<<"${URCAN_GUEST_KEEP:-}"
keep+=("${extra[@]}")
for d in "${keep[@]}"; do
    [ -n "$d" ] && [ -d "$d" ] && (cd "$d" && pwd -P)
done | sort -u >"$out/keep"
: >"$out/stdout"
: >"$out/stderr"

console=$work/console.log
start=$(date +%s.%N)
timeout -k 10 "$timeout_s" qemu-system-x86_64 \
    -machine q35,accel=tcg -cpu max -smp "$smp" -m "$mem" \
    -nodefaults -no-reboot -display none \
    -serial "file:$console" \
    -kernel "$gdir/kernel" -initrd "$gdir/initrd.cpio" \
    -append "console=ttyS0 panic=-1 quiet loglevel=4 cryptomgr.notests tsc=reliable clocksource=tsc ${URCAN_GUEST_APPEND:-}" \
    -virtfs "local,path=/,mount_tag=hostroot,security_model=none,readonly=on,multidevs=remap" \
    -virtfs "local,path=$out,mount_tag=urcanout,security_model=none,multidevs=remap" \
    </dev/null >"$work/qemu.log" 2>&1 &
qpid=$!

# Stream the command's output while it runs; tail ends once qemu has exited and been reaped.
tail -s 0.1 -n +1 -f --pid="$qpid" "$out/stdout" &
tails+=($!)
tail -s 0.1 -n +1 -f --pid="$qpid" "$out/stderr" >&2 &
tails+=($!)

qrc=0
wait "$qpid" || qrc=$?
qpid=
for t in "${tails[@]}"; do wait "$t" 2>/dev/null || true; done
tails=()
end=$(date +%s.%N)

cp "$console" "$gdir/last-console.log" 2>/dev/null || true
if [ "${URCAN_GUEST_VERBOSE:-0}" = 1 ] && [ -f "$out/boot-uptime" ]; then
    printf 'vcan-guest: kernel uptime at command start %ss; total %.1fs (qemu status %s)\n' \
        "$(cat "$out/boot-uptime")" "$(echo "$end - $start" | bc 2>/dev/null || awk "BEGIN{print $end-$start}")" "$qrc" >&2
fi

show_console() {
    echo "---- guest console ($gdir/last-console.log), last 60 lines ----" >&2
    tail -n 60 "$console" >&2 2>/dev/null || true
    if [ -s "$work/qemu.log" ]; then
        echo "---- qemu ----" >&2
        cat "$work/qemu.log" >&2
    fi
    echo "----" >&2
}

status=$(cat "$out/status" 2>/dev/null || true)
case $status in
    '' | *[!0-9]*)
        show_console
        reason=$(sed -n 's/^URCAN-GUEST-FAIL: //p' "$console" 2>/dev/null | head -n1)
        if [ -n "$reason" ]; then
            guest_fail "$reason"
        elif [ "$qrc" = 124 ] || [ "$qrc" = 137 ]; then
            guest_fail "no exit status after ${timeout_s}s (URCAN_GUEST_TIMEOUT); guest killed"
        elif ! grep -q 'urcan-guest: running command' "$console" 2>/dev/null; then
            guest_fail "the guest did not boot to the command (qemu exit status $qrc)"
        else
            guest_fail "the command started but no exit status came back (qemu exit status $qrc)"
        fi
        ;;
esac
exit "$status"

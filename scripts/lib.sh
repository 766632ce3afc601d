# shellcheck shell=bash
# Helpers shared by urcan's scripts. Source it; it defines no behaviour of its own.
# URCAN_ROOT: the repository root. URCAN_CACHE_DIR: where downloads and built artefacts go
# (default $URCAN_ROOT/.cache, git-ignored). URCAN_VENV: the Python venv with the test tools.

URCAN_ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
URCAN_CACHE_DIR=${URCAN_CACHE_DIR:-$URCAN_ROOT/.cache}
URCAN_VENV=${URCAN_VENV:-$URCAN_CACHE_DIR/venv}
export URCAN_ROOT URCAN_CACHE_DIR URCAN_VENV

urcan_log() { printf '%s: %s\n' "${0##*/}" "$*" >&2; }
urcan_die() { printf '%s: error: %s\n' "${0##*/}" "$*" >&2; exit 1; }

# Run a command as root: directly when we are root, else through sudo if there is one.
urcan_as_root() {
    if [ "$(id -u)" = 0 ]; then
        "$@"
    elif command -v sudo >/dev/null 2>&1; then
        sudo "$@"
    else
        urcan_log "need root for: $*"
        return 1
    fi
}

# True when the Debian package is installed.
urcan_have_deb() {
    dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q 'install ok installed'
}

# The vcan mode: "host" (the host kernel has vcan), "guest" (run in the qemu guest) or "auto".
urcan_vcan_mode() {
    local mode=${URCAN_VCAN_MODE:-auto}
    case $mode in
        host | guest) echo "$mode" ;;
        auto)
            if "$URCAN_ROOT/scripts/vcan-up.sh" >/dev/null 2>&1 &&
                ip link show "${URCAN_VCAN:-vcan0}" >/dev/null 2>&1; then
                echo host
            else
                echo guest
            fi
            ;;
        *) urcan_die "URCAN_VCAN_MODE must be host, guest or auto, not '$mode'" ;;
    esac
}

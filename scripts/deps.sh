#!/usr/bin/env bash
# Install everything urcan's tests need. Idempotent: installs only what is missing, and runs
# `apt-get update` only when a Debian package has to be installed.
#
#   Debian packages: can-utils, iproute2, xz-utils, tmux (tests/pendant_terminal.rs runs the pendant
#                    in a tmux pane), rt-tests and stress-ng (scripts/rt-bench.sh: cyclictest, the
#                    machine's latency floor, and a CPU load beside it); plus qemu-system-x86 and busybox-static when the host kernel
#                    has no vcan (then the vcan tests run in a qemu guest).
#   Python:          scripts/python-requirements.txt (python-can, canopen, cantools, eds-utils, mcap,
#                    eclipse-zenoh, rosbags) into a
#                    venv at .cache/venv (URCAN_VENV). The venv lives in the repository, so the guest
#                    (which sees the host's root read-only) sees it.
#   Guest:           the Debian kernel and initramfs, by scripts/guest/build.sh (cached in .cache/guest).
#
# Env: URCAN_VCAN_MODE=host|guest|auto (default auto), URCAN_PYTHON (default python3),
#      URCAN_CACHE_DIR (default .cache in the repository).
set -euo pipefail
# shellcheck source=scripts/lib.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

apt_updated=0
apt_install() {
    local missing=() p
    for p in "$@"; do
        urcan_have_deb "$p" || missing+=("$p")
    done
    [ ${#missing[@]} -eq 0 ] && return 0
    urcan_log "installing Debian packages: ${missing[*]}"
    local log
    log=$(mktemp)
    if [ "$apt_updated" = 0 ]; then
        urcan_as_root apt-get update -qq >"$log" 2>&1 || { cat "$log" >&2; rm -f "$log"; urcan_die "apt-get update failed"; }
        apt_updated=1
    fi
    # apt's chatter (debconf warnings included) is shown only when the install fails.
    urcan_as_root env DEBIAN_FRONTEND=noninteractive \
        apt-get install -y -qq --no-install-recommends "${missing[@]}" >"$log" 2>&1 ||
        { cat "$log" >&2; rm -f "$log"; urcan_die "apt-get install ${missing[*]} failed"; }
    rm -f "$log"
}

# --- Debian packages -------------------------------------------------------------------------
apt_install can-utils iproute2 xz-utils tmux rt-tests stress-ng

mode=$(urcan_vcan_mode)
if [ "$mode" = guest ]; then
    # busybox-static (not busybox): the initramfs has no libc.
    apt_install qemu-system-x86 busybox-static
fi

# --- Python venv with python-can, canopen, cantools, eds-utils (eds-validate) ----------------
req=$URCAN_ROOT/scripts/python-requirements.txt
py=${URCAN_PYTHON:-python3}
command -v "$py" >/dev/null 2>&1 || urcan_die "no $py on PATH (set URCAN_PYTHON)"
if [ ! -x "$URCAN_VENV/bin/python" ] || ! "$URCAN_VENV/bin/python" -c 'import sys' 2>/dev/null; then
    urcan_log "creating Python venv $URCAN_VENV"
    rm -rf "$URCAN_VENV"
    if ! "$py" -m venv "$URCAN_VENV" 2>/dev/null; then
        # Debian's own python3 needs python3-venv (ensurepip) for this.
        pyver=$("$py" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')
        apt_install "python$pyver-venv"
        rm -rf "$URCAN_VENV"
        "$py" -m venv "$URCAN_VENV"
    fi
fi
stamp=$URCAN_VENV/.urcan-requirements
want=$( (cat "$req"; "$URCAN_VENV/bin/python" -VV) | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ] ||
    ! "$URCAN_VENV/bin/python" -c 'import can, canopen, cantools, eds_utils, zenoh, rosbags' 2>/dev/null; then
    urcan_log "installing Python packages from ${req#"$URCAN_ROOT"/}"
    PIP_DISABLE_PIP_VERSION_CHECK=1 "$URCAN_VENV/bin/python" -m pip install -q -r "$req"
    "$URCAN_VENV/bin/python" -c 'import can, canopen, cantools, eds_utils, zenoh, rosbags'
    echo "$want" >"$stamp"
fi

# --- the qemu guest (kernel + initramfs) -----------------------------------------------------
if [ "$mode" = guest ]; then
    "$URCAN_ROOT/scripts/guest/build.sh"
fi

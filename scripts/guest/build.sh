#!/usr/bin/env bash
# Build, or reuse from the cache, the qemu guest that gives the vcan tests a kernel with CAN:
#   .cache/guest/kernel-<pkg>/vmlinuz + modules/  Debian's linux-image-<version>-amd64, fetched with
#                                                  `apt-get download` and unpacked, never installed
#   .cache/guest/kernel                            what qemu boots: the uncompressed vmlinux (PVH)
#   .cache/guest/initrd.cpio                       busybox-static + scripts/guest/init + the modules
# Rebuilds only what changed (kernel package, module list, init, busybox). Prints nothing when
# everything is cached. Env: URCAN_GUEST_KERNEL_PKG overrides the kernel package (default: what
# linux-image-amd64 depends on; NOT the -cloud flavour, which has no CAN).
set -euo pipefail
# shellcheck source=scripts/lib.sh
. "$(dirname "${BASH_SOURCE[0]}")/../lib.sh"

gdir=$URCAN_CACHE_DIR/guest
mkdir -p "$gdir"

# Modules the init loads; their dependencies are added from each module's .modinfo.
# can-bcm: the broadcast manager, which python-can uses for send_periodic (python-canopen's SYNC
# producer and periodic RPDOs).
WANT_MODULES="virtio_pci 9pnet_virtio 9p can-raw can-bcm vcan"

# --- which kernel ----------------------------------------------------------------------------
resolve_kernel_pkg() {
    apt-cache depends linux-image-amd64 2>/dev/null |
        sed -n 's/^ *Depends: <\{0,1\}\(linux-image-[0-9][^ >]*-amd64\)>\{0,1\}$/\1/p' | head -n1
}
pkg=${URCAN_GUEST_KERNEL_PKG:-}
cached=$(cat "$gdir/kernel.pkg" 2>/dev/null || true)
if [ -z "$pkg" ] && [ -n "$cached" ] && [ -f "$gdir/kernel-$cached/vmlinuz" ] &&
    [ -z "$(find /var/lib/apt/lists -maxdepth 1 -name '*Packages*' -newer "$gdir/kernel.pkg" 2>/dev/null | head -n1)" ]; then
    pkg=$cached # apt-cache is slow (~0.8 s); its lists have not changed since we resolved
    resolved=0
else
    resolved=1
fi
if [ -z "$pkg" ]; then
    pkg=$(resolve_kernel_pkg)
    if [ -z "$pkg" ]; then
        if [ -n "$cached" ] && [ -f "$gdir/kernel-$cached/vmlinuz" ]; then
            pkg=$cached # no apt lists: keep using what we have
        else
            urcan_log "apt lists lack linux-image-amd64; running apt-get update"
            urcan_as_root apt-get update -qq
            pkg=$(resolve_kernel_pkg)
        fi
    fi
fi
[ -n "$pkg" ] || urcan_die "could not resolve the kernel package behind linux-image-amd64"
case $pkg in *cloud*) urcan_die "$pkg: the -cloud kernel has no CAN; use the plain -amd64 one" ;; esac

kdir=$gdir/kernel-$pkg
kstamp="$pkg $WANT_MODULES"
if [ "$(cat "$kdir/.stamp" 2>/dev/null)" != "$kstamp" ]; then
    urcan_log "fetching guest kernel $pkg (apt-get download, not installed)"
    tmp=$(mktemp -d "$gdir/fetch.XXXXXX")
    trap 'rm -rf "$tmp"' EXIT
    # apt-get download writes into the current directory; as root it warns that _apt can't write
    # there, which is harmless.
    if ! (cd "$tmp" && apt-get download -q "$pkg" >/dev/null 2>"$tmp/apt.err"); then
        urcan_log "apt-get download failed; running apt-get update and retrying"
        urcan_as_root apt-get update -qq
        (cd "$tmp" && apt-get download -q "$pkg" >/dev/null 2>"$tmp/apt.err") ||
            { cat "$tmp/apt.err" >&2; urcan_die "cannot download $pkg"; }
    fi
    dpkg-deb -x "$tmp"/*.deb "$tmp/root"
    kver=$(basename "$(ls -d "$tmp"/root/lib/modules/*)")
    mods=$tmp/root/lib/modules/$kver
    rm -rf "$kdir.new"
    mkdir -p "$kdir.new/modules"
    cp "$tmp/root/boot/vmlinuz-$kver" "$kdir.new/vmlinuz"
    cp "$tmp/root/boot/config-$kver" "$kdir.new/config"
    grep -qE '^CONFIG_CAN_VCAN=[my]' "$tmp/root/boot/config-$kver" ||
        urcan_die "$pkg has no CONFIG_CAN_VCAN"

    # Resolve dependencies (depth first, so each module comes after what it needs). The package
    # ships no modules.dep (depmod makes it at install), so read "depends=" from .modinfo.
    declare -A seen=()
    order=()
    modfile() { find "$mods/kernel" -name "$1.ko" -o -name "$1.ko.xz" -o -name "$1.ko.zst" | head -n1; }
    modinfo_depends() {
        local f=$1
        case $f in
            *.xz) xz -dc "$f" ;;
            *.zst) zstd -dcq "$f" ;;
            *) cat "$f" ;;
        esac | tr '\0' '\n' | sed -n 's/^depends=//p' | head -n1 | tr ',' ' '
    }
    visit() {
        local name=${1//-/_} f d
        [ -n "${seen[$name]:-}" ] && return 0
        seen[$name]=1
        f=$(modfile "$1")
        [ -z "$f" ] && f=$(modfile "${1//_/-}")
        if [ -z "$f" ]; then
            # built into the kernel is fine
            grep -qE "/(${1//-/_}|${1//_/-})\.ko\$" "$mods/modules.builtin" && return 0
            urcan_die "module $1 not found in $pkg"
        fi
        for d in $(modinfo_depends "$f"); do visit "$d"; done
        case $f in
            *.xz) xz -dc "$f" >"$kdir.new/modules/$name.ko" ;;
            *.zst) zstd -dcq "$f" >"$kdir.new/modules/$name.ko" ;;
            *) cp "$f" "$kdir.new/modules/$name.ko" ;;
        esac
        order+=("$name")
    }
    for m in $WANT_MODULES; do visit "$m"; done
    printf '%s\n' "${order[@]}" >"$kdir.new/modules/order"
    echo "$kver" >"$kdir.new/version"
    echo "$kstamp" >"$kdir.new/.stamp"
    rm -rf "$kdir"
    mv "$kdir.new" "$kdir"
    rm -rf "$tmp"
    trap - EXIT
    echo "$pkg" >"$gdir/kernel.pkg"
fi
# (re)written whenever resolved, so the -newer test above skips apt-cache until the lists change
[ "$resolved" = 0 ] || echo "$pkg" >"$gdir/kernel.pkg"

# --- uncompressed kernel for PVH boot ---------------------------------------------------------
# qemu boots an ELF vmlinux directly through its PVH entry (CONFIG_PVH), skipping the bzImage's
# self-decompression, which under TCG emulation costs several seconds per boot. Falls back to the
# bzImage when the payload cannot be found.
if [ ! -s "$kdir/vmlinux" ] && [ ! -e "$kdir/vmlinux.none" ]; then
    off=$(LC_ALL=C grep -obUaP '\xfd7zXZ\x00' "$kdir/vmlinuz" | head -n1 | cut -d: -f1 || true)
    if [ -n "$off" ]; then
        # xz stops after the payload's stream, so tail may die of SIGPIPE: judge by the output.
        tail -c +$((off + 1)) "$kdir/vmlinuz" | xz -dc --single-stream >"$kdir/vmlinux.new" 2>/dev/null || true
    fi
    if [ -n "$off" ] && [ "$(head -c 4 "$kdir/vmlinux.new" | od -An -c | tr -d ' ')" = '177ELF' ] &&
        grep -qE '^CONFIG_PVH=y' "$kdir/config" 2>/dev/null; then
        mv "$kdir/vmlinux.new" "$kdir/vmlinux"
    else
        rm -f "$kdir/vmlinux.new"
        urcan_log "no xz-compressed ELF payload with PVH in $pkg; booting the bzImage (slower)"
        : >"$kdir/vmlinux.none"
    fi
fi
if [ -s "$kdir/vmlinux" ]; then
    ln -sfn "kernel-$pkg/vmlinux" "$gdir/kernel"
else
    ln -sfn "kernel-$pkg/vmlinuz" "$gdir/kernel"
fi

# --- initramfs -------------------------------------------------------------------------------
bb=$(command -v busybox || true)
[ -n "$bb" ] || urcan_die "no busybox (install busybox-static: scripts/deps.sh)"
bb=$(readlink -f "$bb")
if ldd "$bb" >/dev/null 2>&1; then
    urcan_die "$bb is dynamically linked; the initramfs needs busybox-static"
fi
init=$URCAN_ROOT/scripts/guest/init
istamp=$( (echo "$pkg"; cat "$init" "$bb" "$kdir/modules/order"; cat "$kdir"/modules/*.ko) | sha256sum | cut -d' ' -f1)
if [ "$(cat "$gdir/initrd.stamp" 2>/dev/null)" != "$istamp" ] || [ ! -f "$gdir/initrd.cpio" ]; then
    urcan_log "building initramfs for $pkg"
    stage=$(mktemp -d "$gdir/initrd.XXXXXX")
    trap 'rm -rf "$stage"' EXIT
    mkdir -p "$stage/bin" "$stage/modules" "$stage/proc" "$stage/sys" "$stage/dev" "$stage/newroot"
    cp "$bb" "$stage/bin/busybox"
    cp "$init" "$stage/init"
    chmod 755 "$stage/init" "$stage/bin/busybox"
    cp "$kdir"/modules/* "$stage/modules/"
    (cd "$stage" && find . -mindepth 1 | busybox cpio -o -H newc -R 0:0 2>/dev/null) >"$gdir/initrd.cpio.new"
    mv "$gdir/initrd.cpio.new" "$gdir/initrd.cpio"
    echo "$istamp" >"$gdir/initrd.stamp"
    rm -rf "$stage"
    trap - EXIT
fi

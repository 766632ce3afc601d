"""urcan's bridge against a drive it did not write: python-canopen's LocalNode, loaded from
config/drive.eds, answers for node 1; `urcan emulate --nodes 2,3,4,5,6` answers for the others.
The bridge (`urcan run`) must boot it, configure it over SDO with read-back ("node 1: configured
and verified"), start it, enable it over RPDO1 and run, then stop it cleanly.

The LocalNode and what this check adds to it (NMT boot-up, heartbeat, SYNC -> TPDOs, RPDOs, a
minimal CiA 402 state machine) are tests/python/lib/localnode.py, shared with localnode_eds.py.

The bridge runs bus-paced (`urcan run --pace bus`, the emulator on `--clock sync`): each SYNC
waits for the previous cycle's TPDOs, so a stall of a slow or loaded machine (or of Python's
callbacks) holds the cycle instead of faulting the run; the check is of the protocol, not of the
machine's speed.

Run by scripts/vcan-tests.sh as `python3 tests/python/bridge_localnode.py`; exit 0 = pass. Finds
urcan at $URCAN_BIN, else $CARGO_TARGET_DIR (or target)/release/urcan (vcan-tests.sh builds it).
"""
import json
import os
import subprocess
import sys
import tempfile
import time

import canopen

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "lib"))
import localnode  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
IFACE = os.environ.get("URCAN_VCAN", "vcan0")
# Python callbacks under TCG emulation are slow: 10 ms SYNC (the bridge's default is 2 ms).
# In the TCG guest even the bridge's controller takes milliseconds per cycle (software floating
# point): 50 ms there.
IN_GUEST = os.environ.get("URCAN_IN_GUEST") == "1"
# The emulator's plant solver: the multirate one in the TCG guest, where the reference plant
# cannot keep real time (floating point is emulated in software).
PLANT = ["--plant", "fast"] if IN_GUEST else []
SYNC_US = int(os.environ.get("URCAN_LOCALNODE_SYNC_US", "50000" if IN_GUEST else "10000"))
RUN_S = 5.0


def urcan_bin():
    if os.environ.get("URCAN_BIN"):
        return os.environ["URCAN_BIN"]
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
    for profile in ("release", "debug"):
        p = os.path.join(target, profile, "urcan")
        if os.access(p, os.X_OK):
            return p
    sys.exit(f"bridge_localnode: no urcan binary under {target} (cargo build --release)")


EDS = os.path.join(ROOT, "config", "drive.eds")
OE = localnode.OE


def Drive(network, node_id):
    return localnode.Drive(network, node_id, EDS, "bridge_localnode")


def config_file(tmp):
    with open(os.path.join(ROOT, "config", "ur5.toml")) as f:
        base = f.read()
    p = os.path.join(tmp, "localnode.toml")
    with open(p, "w") as f:
        f.write(base + f"\n[bus]\nsync_period_us = {SYNC_US}\n")
    return p


def wait_for(proc, path, text, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with open(path) as f:
            if text in f.read():
                return True
        if proc.poll() is not None:
            return False
        time.sleep(0.05)
    return False


def check(local_ids, tmp, urcan):
    """LocalNodes for `local_ids`, `urcan emulate` for the other joints, then `urcan run`."""
    cfg = config_file(tmp)
    emu_ids = [n for n in range(1, 7) if n not in local_ids]
    label = f"LocalNode(s) {local_ids}" + (f" + urcan emulate {emu_ids}" if emu_ids else "")
    procs = []
    network = canopen.Network()
    network.connect(interface="socketcan", channel=IFACE)
    drives = [Drive(network, n) for n in local_ids]
    try:
        for d in drives:
            d.power_on()
        emu = None
        if emu_ids:
            emu_out = os.path.join(tmp, "emulate.out")
            emu = subprocess.Popen(
                [urcan, "emulate", "--iface", IFACE, "--config", cfg, *PLANT, "--clock", "sync",
                 "--nodes", ",".join(map(str, emu_ids))],
                stdout=open(emu_out, "w"), stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            )
            procs.append(emu)
            if not wait_for(emu, emu_out, "urcan emulate on", 30):
                print(open(emu_out).read(), file=sys.stderr)
                return [f"{label}: the emulator did not start"]
        run_out, run_err = os.path.join(tmp, "run.out"), os.path.join(tmp, "run.err")
        run = subprocess.Popen(
            [urcan, "run", "--iface", IFACE, "--config", cfg, "--controller", "pd",
             "--duration", str(RUN_S), "--pace", "bus", "--json"],
            stdout=open(run_out, "w"), stderr=open(run_err, "w"), stdin=subprocess.DEVNULL,
        )
        procs.append(run)
        try:
            rc = run.wait(timeout=300)
        except subprocess.TimeoutExpired:
            rc = None
        err = open(run_err).read()
        out = open(run_out).read()
        report = None
        for line in out.splitlines():
            if line.startswith("{"):
                report = json.loads(line)
        problems = []
        for n in range(1, 7):
            if f"node {n}: configured and verified" not in err:
                problems.append(f"urcan did not configure and verify node {n}")
        # Running needs every drive to answer each SYNC in time: in the guest the emulator runs
        # its multirate plant (`--plant fast`, PLANT), which keeps real time there.
        if "controller running" not in err:
            problems.append("the bridge never reached Running")
        # At the guest's 50 ms SYNC the pd gains (tuned for 2 ms) cannot hold the emulated
        # elbow: it sagged 1.02 rad here, and an arm that far off must stop. So in the guest the
        # run either rides through or ends in the supervisor's fault naming the joint — its
        # following error, or its speed as it falls (measured: "node 3: joint speed over the
        # limit 3.5437 rad/s") — and the protocol checks above and below hold either way
        # (configured, running, quick-stopped out of Operation enabled); on a host at 10 ms it
        # must ride through.
        detail = (report or {}).get("fault_detail") or {}
        following = (IN_GUEST and detail.get("kind") == "supervision"
                     and detail.get("check") in ("following_error", "speed_limit")
                     and (report.get("fault") or "").startswith(f"node {detail.get('node')}: "))
        if rc != 0 and not following:
            problems.append(f"urcan run exited with {rc}")
        # In the guest a few TPDOs are late (Python and the bridge's floating point under
        # TCG); on a real kernel none may be missing.
        missing_ok = 10 if IN_GUEST else 0
        if (report is None or report.get("tpdo_missing", 1 << 30) > missing_ok
                or (report.get("fault") and not following)):
            problems.append(f"report: {report}")
        for d in drives:
            if not d.reached_oe:
                problems.append(f"LocalNode {d.id} never reached Operation enabled")
            if d.sw == OE:
                problems.append(f"LocalNode {d.id} was left in Operation enabled")
        print(
            f"bridge_localnode: {label} at {SYNC_US} us SYNC: "
            + "; ".join(
                f"node {d.id}: {d.bootups} boot-up(s), {d.syncs} SYNCs answered, final statusword "
                f"0x{d.sw:04X}, NMT {d.node.nmt.state}" for d in drives)
            + f"; urcan run exit {rc}, report {report}"
        )
        if problems:
            print("---- urcan run stderr ----\n" + err[-4000:], file=sys.stderr)
        if emu is not None and emu.poll() is None:
            emu.send_signal(2)
            emu.wait(timeout=20)
            if emu.returncode != 0:
                problems.append(f"emulator exited {emu.returncode}")
        return [f"{label}: {p}" for p in problems]
    finally:
        for d in drives:
            d.stop.set()
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
        network.disconnect()


def serve(ids):
    """`--serve 1,2,...`: only the LocalNode drives, until SIGINT/SIGTERM (for tests/vcan_*.rs)."""
    return localnode.serve(ids, EDS, IFACE, "bridge_localnode")


def main():
    if len(sys.argv) == 3 and sys.argv[1] == "--serve":
        return serve([int(x) for x in sys.argv[2].split(",")])
    urcan = urcan_bin()
    problems = []
    for ids in ([1], [1, 2, 3, 4, 5, 6]):
        problems += check(ids, tempfile.mkdtemp(prefix="urcan-localnode-"), urcan)
    for p in problems:
        print(f"bridge_localnode: FAILED: {p}", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())

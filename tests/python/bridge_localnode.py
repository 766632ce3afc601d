"""urcan's bridge against a drive it did not write: python-canopen's LocalNode, loaded from
config/drive.eds, answers for node 1; `urcan emulate --nodes 2,3,4,5,6` answers for the others.
The bridge (`urcan run`) must boot it, configure it over SDO with read-back ("node 1: configured
and verified"), start it, enable it over RPDO1 and run, then stop it cleanly.

What python-canopen 2.4.1's LocalNode does and does not do (so this script supplies the rest):
- SDO: its SdoServer serves the EDS objects and stores writes in `data_store` without any PDO
  mapping rules; reads of objects never written return the EDS DefaultValue. Enough for urcan's
  plan (identity checks, PDO remapping, heartbeats, 0x6072, 0x1006, 0x2010) and its read-back.
- NMT: on reset communication it sets its state to INITIALISING but sends no boot-up and never
  enters PRE-OPERATIONAL by itself (only a local `nmt.send_command` does that); its heartbeat task
  would then keep sending 701#00, which a master must read as repeated boot-ups. CiA 301 wants
  one boot-up, then PRE-OPERATIONAL. A listener here does that, and restores the communication
  objects (0x1000-0x1FFF) to the EDS defaults as a reset communication must.
- Heartbeat: LocalNode's producer uses python-can's send_periodic (the kernel's CAN_BCM on
  SocketCAN). A plain thread produces it here instead, so the check does not depend on can-bcm.
- PDOs and CiA 402: a LocalNode neither answers SYNC nor applies RPDOs. Here, on SYNC, TPDO1 is
  packed from whatever mapping the bridge wrote (0x1A00, COB-ID 0x1800:01) and the RPDO1 received
  in the previous cycle (mapping 0x1600) is applied (CiA 301 synchronous RPDO); a minimal CiA 402
  state machine follows the controlword, and TPDO2 (0x1A01) is sent when the statusword changes.

The bridge runs bus-paced (`urcan run --pace bus`, the emulator on `--clock sync`): each SYNC
waits for the previous cycle's TPDOs, so a stall of a slow or loaded machine (or of Python's
callbacks) holds the cycle instead of faulting the run; the check is of the protocol, not of the
machine's speed.

Run by scripts/vcan-tests.sh as `python3 tests/python/bridge_localnode.py`; exit 0 = pass. Finds
urcan at $URCAN_BIN, else $CARGO_TARGET_DIR (or target)/release/urcan (vcan-tests.sh builds it).
"""
import json
import os
import struct
import subprocess
import sys
import tempfile
import threading
import time

import can
import canopen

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


# CiA 402 statuswords (remote bit 9 set) and controlword decoding.
SOD, RTSO, SO, OE, QSA, FAULT = 0x0240, 0x0221, 0x0223, 0x0237, 0x0207, 0x0208


def next_state(sw, cw, prev_cw):
    if sw == FAULT:
        return SOD if (cw & 0x80) and not (prev_cw & 0x80) else FAULT
    if cw & 0x02 == 0:  # disable voltage
        return SOD
    if cw & 0x04 == 0:  # quick stop
        return QSA if sw == OE else SOD
    if cw & 0x87 == 0x06:  # shutdown
        return RTSO if sw in (SOD, SO, OE) else sw
    if cw & 0x8F == 0x07:  # switch on / disable operation
        return SO if sw in (RTSO, OE) else sw
    if cw & 0x8F == 0x0F:  # enable operation (via Switched on)
        return {RTSO: SO, SO: OE, QSA: OE}.get(sw, sw)
    return sw


class Drive:
    """LocalNode plus the NMT, heartbeat, PDO and CiA 402 behaviour it lacks."""

    def __init__(self, network, node_id):
        NODE = self.id = node_id
        self.node = canopen.LocalNode(NODE, os.path.join(ROOT, "config", "drive.eds"))
        network.add_node(self.node)
        self.net = network
        self.bus = network.bus
        # Our heartbeat thread replaces LocalNode's BCM task.
        self.node.nmt.start_heartbeat = self._start_hb
        self.node.nmt.stop_heartbeat = lambda: self._start_hb(0)
        self.node.nmt.update_heartbeat = lambda: None
        self.hb_ms = 0
        self.hb_wake = threading.Event()
        self.stop = threading.Event()
        self.lock = threading.Lock()
        self.pending_rpdo = None
        self.cw = 0
        self.sw = SOD
        self.syncs = 0
        self.bootups = 0
        self.cws = []
        self.reached_oe = False
        self.node.data_store.setdefault(0x6041, {})[0] = struct.pack("<H", self.sw)
        network.subscribe(0x000, self.on_nmt)
        network.subscribe(0x080, self.on_sync)
        for cob in range(0x200, 0x580, 0x100):
            network.subscribe(cob + NODE, self.on_rpdo)
        threading.Thread(target=self._hb_loop, daemon=True).start()

    # --- NMT and heartbeat ------------------------------------------------------------------
    def _start_hb(self, ms):
        self.hb_ms = int(ms)
        self.hb_wake.set()

    def _hb_loop(self):
        while not self.stop.is_set():
            ms = self.hb_ms
            if ms > 0:
                self.send(0x700 + self.id, [self.node.nmt._state])
                self.hb_wake.wait(ms / 1000.0)
            else:
                self.hb_wake.wait(0.5)
            self.hb_wake.clear()

    def power_on(self):
        self.boot()

    def boot(self):
        # CiA 301: reset communication restores 0x1000-0x1FFF, then boot-up, then PRE-OPERATIONAL.
        with self.lock:
            for index in [i for i in self.node.data_store if 0x1000 <= i <= 0x1FFF]:
                del self.node.data_store[index]
            self.pending_rpdo = None
        self.hb_ms = 0
        self.node.nmt._state = 0
        self.send(0x700 + self.id, [0])
        self.bootups += 1
        self.node.nmt.send_command(0x80)  # -> PRE-OPERATIONAL, heartbeat from 0x1017

    def on_nmt(self, can_id, data, timestamp):
        cmd, target = data[0], data[1]
        if target not in (0, self.id):
            return
        if cmd in (0x81, 0x82):  # reset node / reset communication
            self.boot()
        elif cmd == 0x01:
            self.send_tpdo(1, force=True)  # event-driven TPDO2 once on entering OPERATIONAL

    # --- PDOs ---------------------------------------------------------------------------------
    def get(self, index, sub):
        return self.node.get_data(index, sub)

    def u32(self, index, sub):
        return struct.unpack("<I", self.get(index, sub)[:4])[0]

    def mapping(self, map_index):
        n = self.get(map_index, 0)[0]
        return [self.u32(map_index, i) for i in range(1, n + 1)]

    def pack(self, map_index):
        out = b""
        for e in self.mapping(map_index):
            index, sub, bits = e >> 16, (e >> 8) & 0xFF, e & 0xFF
            out += self.get(index, sub)[: bits // 8]
        return out

    def send(self, cob, data):
        try:
            self.bus.send(can.Message(arbitration_id=cob, data=bytes(data), is_extended_id=False))
        except can.CanError as e:
            print(f"bridge_localnode: send {cob:03X}: {e}", file=sys.stderr)

    def send_tpdo(self, k, force=False):
        cob = self.u32(0x1800 + k, 1)
        if cob & 0x80000000 or self.node.nmt.state != "OPERATIONAL" and not force:
            return
        self.send(cob & 0x7FF, self.pack(0x1A00 + k))

    def on_sync(self, can_id, data, timestamp):
        if self.node.nmt.state != "OPERATIONAL":
            return
        with self.lock:
            self.syncs += 1
            # TPDO1 (synchronous): the state sampled at this SYNC.
            if self.get(0x1800, 2)[0] in range(1, 241):
                self.send_tpdo(0)
            # Synchronous RPDO1 received in the last cycle takes effect now.
            rpdo, self.pending_rpdo = self.pending_rpdo, None
            if rpdo is not None:
                self.apply_rpdo(rpdo)

    def on_rpdo(self, can_id, data, timestamp):
        cob = self.u32(0x1400, 1)
        if cob & 0x80000000 or can_id != cob & 0x7FF or self.node.nmt.state != "OPERATIONAL":
            return
        with self.lock:
            if self.get(0x1400, 2)[0] <= 240:
                self.pending_rpdo = bytes(data)
            else:
                self.apply_rpdo(bytes(data))

    def apply_rpdo(self, data):
        pos = 0
        for e in self.mapping(0x1600):
            index, sub, bits = e >> 16, (e >> 8) & 0xFF, e & 0xFF
            self.node.data_store.setdefault(index, {})[sub] = data[pos : pos + bits // 8]
            pos += bits // 8
        cw = struct.unpack("<H", self.get(0x6040, 0))[0]
        self.cws.append(cw)
        new = next_state(self.sw, cw, self.cw)
        self.cw = cw
        # Modes of operation display follows 0x6060.
        self.node.data_store.setdefault(0x6061, {})[0] = self.get(0x6060, 0)
        if new != self.sw:
            self.sw = new
            self.reached_oe |= new == OE
            self.node.data_store.setdefault(0x6041, {})[0] = struct.pack("<H", new)
            self.send_tpdo(1)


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
    import signal

    network = canopen.Network()
    network.connect(interface="socketcan", channel=IFACE)
    drives = [Drive(network, n) for n in ids]
    for d in drives:
        d.power_on()
    print(f"bridge_localnode: serving LocalNode(s) {ids} on {IFACE}", flush=True)
    done = threading.Event()
    signal.signal(signal.SIGINT, lambda *a: done.set())
    signal.signal(signal.SIGTERM, lambda *a: done.set())
    while not done.wait(0.2):
        pass
    for d in drives:
        d.stop.set()
    print("bridge_localnode: statuswords " + " ".join(f"{d.id}:0x{d.sw:04X}" for d in drives),
          flush=True)
    network.disconnect()
    return 0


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

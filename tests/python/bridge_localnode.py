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
NODE = 1
# Python callbacks under TCG emulation are slow: 10 ms SYNC (the bridge's default is 2 ms).
SYNC_US = int(os.environ.get("URCAN_LOCALNODE_SYNC_US", "10000"))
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

    def __init__(self, network):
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
                self.send(0x700 + NODE, [self.node.nmt._state])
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
        self.send(0x700 + NODE, [0])
        self.bootups += 1
        self.node.nmt.send_command(0x80)  # -> PRE-OPERATIONAL, heartbeat from 0x1017

    def on_nmt(self, can_id, data, timestamp):
        cmd, target = data[0], data[1]
        if target not in (0, NODE):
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


def main():
    urcan = urcan_bin()
    tmp = tempfile.mkdtemp(prefix="urcan-localnode-")
    cfg = config_file(tmp)
    procs = []
    network = canopen.Network()
    network.connect(interface="socketcan", channel=IFACE)
    drive = Drive(network)
    try:
        drive.power_on()
        emu_out = os.path.join(tmp, "emulate.out")
        emu = subprocess.Popen(
            [urcan, "emulate", "--iface", IFACE, "--config", cfg, "--nodes", "2,3,4,5,6"],
            stdout=open(emu_out, "w"), stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
        )
        procs.append(emu)
        if not wait_for(emu, emu_out, "urcan emulate on", 30):
            print(open(emu_out).read(), file=sys.stderr)
            print("bridge_localnode: the emulator did not start", file=sys.stderr)
            return 1
        run_out, run_err = os.path.join(tmp, "run.out"), os.path.join(tmp, "run.err")
        run = subprocess.Popen(
            [urcan, "run", "--iface", IFACE, "--config", cfg, "--controller", "sp",
             "--duration", str(RUN_S), "--json"],
            stdout=open(run_out, "w"), stderr=open(run_err, "w"), stdin=subprocess.DEVNULL,
        )
        procs.append(run)
        try:
            rc = run.wait(timeout=90)
        except subprocess.TimeoutExpired:
            rc = None
        err = open(run_err).read()
        out = open(run_out).read()
        problems = []
        if "node 1: configured and verified" not in err:
            problems.append("urcan did not configure and verify node 1 (the LocalNode)")
        if "controller running" not in err:
            problems.append("the bridge never reached Running with the LocalNode")
        if rc != 0:
            problems.append(f"urcan run exited with {rc}")
        report = None
        for line in out.splitlines():
            if line.startswith("{"):
                report = json.loads(line)
        if report is None:
            problems.append("no JSON report")
        elif report.get("tpdo_missing") != 0 or report.get("fault") is not None:
            problems.append(f"report: {report}")
        # The LocalNode went through the CiA 402 sequence and was disabled at the end.
        if not drive.reached_oe:
            problems.append("the LocalNode never reached Operation enabled")
        if drive.sw == OE:
            problems.append("the LocalNode was left in Operation enabled")
        print(
            f"bridge_localnode: LocalNode node 1 + urcan emulate nodes 2-6 at {SYNC_US} us SYNC: "
            f"{drive.bootups} boot-ups, {drive.syncs} SYNCs answered, final statusword "
            f"0x{drive.sw:04X}, NMT {drive.node.nmt.state}; report {report}"
        )
        if problems:
            print("---- urcan run stderr ----\n" + err[-6000:], file=sys.stderr)
            for p in problems:
                print(f"bridge_localnode: FAILED: {p}", file=sys.stderr)
            return 1
        emu.send_signal(2)
        emu.wait(timeout=20)
        if emu.returncode != 0:
            print(f"bridge_localnode: FAILED: emulator exited {emu.returncode}", file=sys.stderr)
            return 1
        return 0
    finally:
        drive.stop.set()
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
        network.disconnect()


if __name__ == "__main__":
    sys.exit(main())

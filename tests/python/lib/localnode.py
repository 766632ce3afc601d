"""A CiA 402 drive built on python-canopen's LocalNode from any EDS, for the Python checks that
put urcan's master against drives it did not write (tests/python/bridge_localnode.py with
config/drive.eds, tests/python/localnode_eds.py with third-party EDS files).

What python-canopen 2.4.1's LocalNode does and does not do (so this class supplies the rest):
- SDO: its SdoServer serves the EDS objects and stores writes in `data_store`; it aborts a write
  to an object the EDS does not list as writable (0x06010002) and an access to one it does not
  list (0x06020000), but checks no PDO mapping rules. Reads of objects never written return the
  EDS DefaultValue.
- NMT: on reset communication it sets its state to INITIALISING but sends no boot-up and never
  enters PRE-OPERATIONAL by itself (only a local `nmt.send_command` does that); its heartbeat task
  would then keep sending 7xx#00, which a master must read as repeated boot-ups. CiA 301 wants
  one boot-up, then PRE-OPERATIONAL. A listener here does that, and restores the communication
  objects (0x1000-0x1FFF) to the EDS defaults as a reset communication must.
- Heartbeat: LocalNode's producer uses python-can's send_periodic (the kernel's CAN_BCM on
  SocketCAN). A plain thread produces it here instead, so the checks do not depend on can-bcm.
- PDOs and CiA 402: a LocalNode neither answers SYNC nor applies RPDOs. Here every PDO the EDS
  has is served from whatever the master configured: on SYNC the synchronous TPDOs (transmission
  type 1..240, every n-th SYNC) are packed from their mappings (0x1A00.., COB-ID 0x1800..:01), the
  synchronous RPDOs received in the previous cycle are applied (CiA 301), event-driven TPDOs
  (254/255) are sent when their data change and when their event timer (sub 5) runs out. A
  minimal CiA 402 state machine follows the controlword (from an RPDO or SDO), 0x6061 follows
  0x6060.
- Motion: in Operation enabled in cyclic synchronous position mode (8) the drive is ideal: the
  position actual value 0x6064 takes the target 0x607A applied at the SYNC, so a master sees its
  position targets followed.
"""
import os
import struct
import sys
import threading
import time

import can
import canopen

# CiA 402 statuswords (remote bit 9 set) and controlword decoding.
SOD, RTSO, SO, OE, QSA, FAULT = 0x0240, 0x0221, 0x0223, 0x0237, 0x0207, 0x0208
CSP = 8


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
    """LocalNode from `eds` at `node_id`, plus the NMT, heartbeat, PDO and CiA 402 behaviour it
    lacks."""

    def __init__(self, network, node_id, eds, tag="localnode"):
        self.id = node_id
        self.tag = tag
        self.node = canopen.LocalNode(node_id, eds)
        network.add_node(self.node)
        self.net = network
        self.bus = network.bus
        od = self.node.object_dictionary
        self.rpdos = [k for k in range(512) if 0x1400 + k in od and 0x1600 + k in od]
        self.tpdos = [k for k in range(512) if 0x1800 + k in od and 0x1A00 + k in od]
        # Our heartbeat thread replaces LocalNode's BCM task.
        self.node.nmt.start_heartbeat = self._start_hb
        self.node.nmt.stop_heartbeat = lambda: self._start_hb(0)
        self.node.nmt.update_heartbeat = lambda: None
        self.hb_ms = 0
        self.hb_wake = threading.Event()
        self.stop = threading.Event()
        self.lock = threading.RLock()
        self.pending = {}
        self.sync_count = {}
        self.last_event = {}
        self.cw = 0
        self.sw = SOD
        self.syncs = 0
        self.bootups = 0
        self.reached_oe = False
        self.oe_modes = set()
        self.has = lambda index: index in od
        self.fill_undefined(0x0000, 0xFFFF)
        self._store(0x6041, 0, struct.pack("<H", self.sw))
        self.node.add_write_callback(self.on_sdo_write)
        network.subscribe(0x000, self.on_nmt)
        network.subscribe(0x080, self.on_sync)
        for cob in range(0x200, 0x580, 0x100):
            network.subscribe(cob + node_id, self.on_rpdo)
        threading.Thread(target=self._hb_loop, daemon=True).start()

    def fill_undefined(self, lo, hi):
        """A value for every object in lo..=hi the EDS gives no DefaultValue: zero of its type
        (empty for strings), and for 0x1018:1..3 the identity of the EDS's [DeviceInfo]. A
        LocalNode would otherwise abort a read of it with 0x08000024 (no data available), and a
        device always holds some value. The emulator (`urcan emulate --eds`) does the same."""
        od = self.node.object_dictionary
        info = od.device_information
        ident = {1: info.vendor_number, 2: info.product_number, 3: info.revision_number}
        for index in list(od.keys()):
            if not isinstance(index, int) or not lo <= index <= hi:
                continue
            obj = od[index]
            subs = obj.subindices.items() if hasattr(obj, "subindices") else [(0, obj)]
            for sub, var in subs:
                if var.default is not None or getattr(var, "value", None) is not None:
                    continue
                if index == 0x1018 and ident.get(sub) is not None:
                    raw = struct.pack("<I", ident[sub])
                else:
                    raw = bytes(len(var.encode_raw(0))) if var.fixed_size else b""
                self.node.data_store.setdefault(index, {})[sub] = raw

    def _store(self, index, sub, data):
        if self.has(index):
            self.node.data_store.setdefault(index, {})[sub] = bytes(data)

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
            self.fill_undefined(0x1000, 0x1FFF)
            self.pending = {}
            self.sync_count = {}
            self.last_event = {}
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
            with self.lock:
                self.last_event = {}
                self.send_event_tpdos(force=True)  # event-driven TPDOs once on entering OPERATIONAL

    # --- PDOs ---------------------------------------------------------------------------------
    def get(self, index, sub):
        return self.node.get_data(index, sub)

    def u32(self, index, sub):
        return struct.unpack("<I", self.get(index, sub)[:4])[0]

    def u8(self, index, sub):
        return self.get(index, sub)[0]

    def mapping(self, map_index):
        n = self.u8(map_index, 0)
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
            print(f"{self.tag}: send {cob:03X}: {e}", file=sys.stderr)

    def operational(self):
        return self.node.nmt.state == "OPERATIONAL"

    def tpdo_cob(self, k):
        cob = self.u32(0x1800 + k, 1)
        return None if cob & 0x80000000 else cob & 0x7FF

    def send_tpdo(self, k):
        cob = self.tpdo_cob(k)
        if cob is None:
            return
        data = self.pack(0x1A00 + k)
        self.last_event[k] = (data, time.monotonic())
        self.send(cob, data)

    def ttype(self, comm, default=255):
        try:
            return self.u8(comm, 2)
        except Exception:
            return default

    def event_timer_ms(self, k):
        try:
            return struct.unpack("<H", self.get(0x1800 + k, 5)[:2])[0]
        except Exception:
            return 0

    def send_event_tpdos(self, force=False):
        if not self.operational() and not force:
            return
        for k in self.tpdos:
            if self.ttype(0x1800 + k) < 254 or self.tpdo_cob(k) is None:
                continue
            last = self.last_event.get(k)
            due = last is None or last[0] != self.pack(0x1A00 + k)
            timer = self.event_timer_ms(k)
            if last is not None and timer > 0 and time.monotonic() - last[1] >= timer / 1000.0:
                due = True
            if due or force:
                self.send_tpdo(k)

    def on_sync(self, can_id, data, timestamp):
        if not self.operational():
            return
        with self.lock:
            self.syncs += 1
            # Synchronous TPDOs: the state sampled at this SYNC.
            for k in self.tpdos:
                t = self.ttype(0x1800 + k)
                if 1 <= t <= 240 and self.tpdo_cob(k) is not None:
                    n = self.sync_count.get(k, 0) + 1
                    self.sync_count[k] = n
                    if n % t == 0:
                        self.send_tpdo(k)
            # Synchronous RPDOs received in the last cycle take effect now.
            pending, self.pending = self.pending, {}
            for k, rpdo in sorted(pending.items()):
                self.apply_rpdo(k, rpdo)
            self.follow_target()
            self.send_event_tpdos()

    def rpdo_of(self, can_id):
        for k in self.rpdos:
            cob = self.u32(0x1400 + k, 1)
            if not cob & 0x80000000 and cob & 0x7FF == can_id:
                return k
        return None

    def on_rpdo(self, can_id, data, timestamp):
        if not self.operational():
            return
        with self.lock:
            k = self.rpdo_of(can_id)
            if k is None:
                return
            if self.ttype(0x1400 + k) <= 240:
                self.pending[k] = bytes(data)
            else:
                self.apply_rpdo(k, bytes(data))
                self.send_event_tpdos()

    def apply_rpdo(self, k, data):
        pos = 0
        written = set()
        for e in self.mapping(0x1600 + k):
            index, sub, bits = e >> 16, (e >> 8) & 0xFF, e & 0xFF
            self._store(index, sub, data[pos : pos + bits // 8])
            written.add(index)
            pos += bits // 8
        if 0x6040 in written:
            self.on_controlword()
        if 0x6060 in written:
            self.on_mode()

    # --- CiA 402 ------------------------------------------------------------------------------
    def on_sdo_write(self, index, subindex, od, data, **_):
        # Called by LocalNode before it stores an SDO download, with the bytes it will store.
        if index not in (0x6040, 0x6060):
            return
        with self.lock:
            if index == 0x6040:
                self.on_controlword(bytes(data))
            else:
                self.on_mode(bytes(data))
            self.send_event_tpdos()

    def on_mode(self, data=None):
        if self.has(0x6060):
            self._store(0x6061, 0, data if data is not None else self.get(0x6060, 0))

    def mode(self):
        return struct.unpack("<b", self.get(0x6061, 0)[:1])[0] if self.has(0x6061) else 0

    def on_controlword(self, data=None):
        cw = struct.unpack("<H", data if data is not None else self.get(0x6040, 0))[0]
        new = next_state(self.sw, cw, self.cw)
        self.cw = cw
        if new != self.sw:
            self.sw = new
            if new == OE:
                self.reached_oe = True
                self.oe_modes.add(self.mode())
            self._store(0x6041, 0, struct.pack("<H", new))

    def follow_target(self):
        """An ideal CSP drive: the position actual value is the target applied at this SYNC."""
        if self.sw == OE and self.mode() == CSP and self.has(0x607A) and self.has(0x6064):
            self._store(0x6064, 0, self.get(0x607A, 0))


def serve(ids, eds, iface, tag):
    """Only the LocalNode drives for `ids`, until SIGINT/SIGTERM (for tests/vcan_*.rs)."""
    import signal

    network = canopen.Network()
    network.connect(interface="socketcan", channel=iface)
    drives = [Drive(network, n, eds, tag) for n in ids]
    for d in drives:
        d.power_on()
    print(f"{tag}: serving LocalNode(s) {ids} on {iface} from {os.path.basename(eds)}", flush=True)
    done = threading.Event()
    signal.signal(signal.SIGINT, lambda *a: done.set())
    signal.signal(signal.SIGTERM, lambda *a: done.set())
    while not done.wait(0.2):
        pass
    for d in drives:
        d.stop.set()
    print(f"{tag}: statuswords " + " ".join(f"{d.id}:0x{d.sw:04X}" for d in drives), flush=True)
    network.disconnect()
    return 0

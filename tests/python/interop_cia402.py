#!/usr/bin/env python3
"""python-canopen as the CiA 402 master of urcan's six emulated drives on a real vcan:
identity and supported modes over SDO, BaseNode402 with config/drive.eds brings every node to
OPERATION ENABLED in CYCLIC SYNCHRONOUS TORQUE within python-canopen's own default timeouts,
TPDO1 arrives on every SYNC of python-canopen's SYNC producer, and a target torque sent by RPDO
moves the joint in the commanded direction. Run by scripts/vcan-tests.sh; exits non-zero on
failure."""
import os
import pathlib
import sys
import threading
import time
from collections import Counter

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent / "lib"))
import can  # noqa: E402
import canopen  # noqa: E402
from canopen.profiles.p402 import BaseNode402  # noqa: E402
from urcan_proc import EDS, IFACE, Emulator  # noqa: E402

NODES = range(1, 7)
# SYNC period in s (python-can's send_periodic: the kernel's broadcast manager). 10 ms on a host
# with vcan; 80 ms in the qemu guest, where pure TCG emulation makes one SYNC of the six-joint
# plant cost ~17 ms of CPU (vs ~0.16 ms natively): at 10 ms the emulator would fall behind and
# queue SYNCs (and SDO requests behind them). URCAN_SYNC_PERIOD overrides.
SYNC_PERIOD = float(os.environ.get("URCAN_SYNC_PERIOD")
                    or (0.08 if os.environ.get("URCAN_IN_GUEST") else 0.01))


def check(cond, what):
    if not cond:
        raise AssertionError(what)
    print(f"  ok: {what}")


class Counting(can.Listener):
    """Counts frames per id on its own socket while `active`."""

    def __init__(self):
        self.counts = Counter()
        self.active = False
        self.lock = threading.Lock()

    def on_message_received(self, msg):
        if self.active:
            with self.lock:
                self.counts[msg.arbitration_id] += 1


def position(node) -> int:
    """0x6064 from the next TPDO1 of this node."""
    pdo = node.tpdo_pointers[0x6064].pdo_parent
    if pdo.wait_for_reception(timeout=2.0) is None:
        raise AssertionError(f"node {node.id}: no TPDO1 within 2 s")
    return node.tpdo_values[0x6064]


def main() -> int:
    with Emulator() as emu:
        net = canopen.Network()
        net.connect(interface="socketcan", channel=IFACE)
        mon_bus = can.Bus(interface="socketcan", channel=IFACE)
        counting = Counting()
        notifier = can.Notifier(mon_bus, [counting], timeout=0.1)
        try:
            nodes = {}
            for n in NODES:
                node = BaseNode402(n, EDS)
                net.add_node(node)
                node.sdo.RESPONSE_TIMEOUT = 2.0  # generous for SDO under emulation
                nodes[n] = node
            for node in nodes.values():
                node.nmt.wait_for_heartbeat(timeout=10)
            check(all(nd.nmt.state == "PRE-OPERATIONAL" for nd in nodes.values()),
                  "all six nodes pre-operational (heartbeat)")

            # Identity, device type, supported modes over SDO.
            for n, node in nodes.items():
                check(node.sdo[0x1000].raw == 0x00020192, f"node {n}: 0x1000 = 0x00020192")
                ident = [node.sdo[0x1018][s].raw for s in (1, 2, 3, 4)]
                check(ident == [0x00555243, 0x402, 0x00010000, n],
                      f"node {n}: 0x1018 = {[hex(v) for v in ident]}")
                modes = node.sdo[0x6502].raw
                check(modes & (1 << 7) and modes & (1 << 8) and modes & (1 << 9),
                      f"node {n}: 0x6502 = 0x{modes:08X} (CSP, CSV, CST)")

            # BaseNode402: PDO configuration read over SDO; the statusword comes by TPDO2.
            # TPDO2 (statusword, mode display) is event-driven. Once python-canopen has received
            # it twice it takes it for periodic and waits at most 0.2 s for the next one after
            # each controlword; under TCG emulation a state change can take longer than that. So
            # this master, like many, configures an event timer (0x1801:05, ms) that refreshes
            # TPDO2 every 100 ms even without a change; the drive applies it on NMT start.
            for node in nodes.values():
                node.sdo[0x1801][5].raw = 100
                check(node.sdo[0x1801][5].raw == 100, f"node {node.id}: TPDO2 event timer 100 ms")
            for node in nodes.values():
                node.setup_402_state_machine()
                check(0x6041 in node.tpdo_values and 0x6040 in node.rpdo_pointers
                      and 0x6061 in node.tpdo_values and 0x6071 in node.rpdo_pointers,
                      f"node {node.id}: statusword/mode display by TPDO, controlword/torque by RPDO")
            # The master's cyclic part: SYNC, and RPDO1 (synchronous, so sent periodically).
            net.sync.start(SYNC_PERIOD)
            for node in nodes.values():
                node.rpdo[1].start(SYNC_PERIOD)
            net.nmt.state = "OPERATIONAL"
            for node in nodes.values():
                node.nmt.wait_for_heartbeat(timeout=10)
                deadline = time.monotonic() + 5
                while node.nmt.state != "OPERATIONAL" and time.monotonic() < deadline:
                    node.nmt.wait_for_heartbeat(timeout=5)
                check(node.nmt.state == "OPERATIONAL", f"node {node.id} operational")

            for node in nodes.values():
                t0 = time.monotonic()
                node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"  # SDO 0x6060, confirmed by TPDO2
                check(node.tpdo_values[0x6061] == 10,
                      f"node {node.id}: mode display CST by TPDO2 ({time.monotonic() - t0:.3f} s)")
                t0 = time.monotonic()
                # python-canopen gives each CiA 402 step 0.2-0.4 s. Under TCG emulation the
                # emulator runs ~100x slower than on a host, and a state change sometimes misses
                # that window (about 1 run in 4); in the guest, and only there, a step that timed
                # out is tried again (at most twice) and the retry is printed.
                for attempt in range(3 if os.environ.get("URCAN_IN_GUEST") else 1):
                    try:
                        node.state = "OPERATION ENABLED"  # raises after python-canopen's timeouts
                        break
                    except RuntimeError as e:
                        if attempt == 2 or not os.environ.get("URCAN_IN_GUEST"):
                            raise
                        print(f"node {node.id}: {e}; retrying (slow guest)", flush=True)
                check(node.state == "OPERATION ENABLED",
                      f"node {node.id}: OPERATION ENABLED in {time.monotonic() - t0:.3f} s, "
                      f"statusword 0x{node.statusword:04X}")
            for node in nodes.values():
                check(node.sdo[0x6061].raw == 10 and node.sdo[0x6041].raw & 0x6F == 0x27,
                      f"node {node.id}: SDO agrees (0x6061 = 10, 0x6041 operation enabled)")

            # TPDO1 on every SYNC, from every node, over about a second.
            time.sleep(0.2)
            counting.active = True
            time.sleep(1.0)
            counting.active = False
            time.sleep(0.1)
            with counting.lock:
                counts = dict(counting.counts)
            syncs = counts.get(0x080, 0)
            check(syncs >= 0.5 / SYNC_PERIOD, f"{syncs} SYNC frames in ~1 s at {SYNC_PERIOD * 1e3:.0f} ms")
            for n in NODES:
                t1 = counts.get(0x180 + n, 0)
                check(abs(t1 - syncs) <= 3, f"node {n}: {t1} TPDO1 for {syncs} SYNC")

            # Target torque by RPDO moves the joint the commanded way (lockstep: the plant
            # advances 2 ms per SYNC, so 40 SYNCs are 80 ms of arm time): +10 % of rated motor
            # torque on the wrist joint 6, +50 % on the base joint 1, -30 % on joint 5.
            pushes = {6: 100, 1: 500, 5: -300}
            before = {n: position(nodes[n]) for n in pushes}
            for n, permille in pushes.items():
                nodes[n].rpdo_pointers[0x6071].raw = permille
            time.sleep(40 * SYNC_PERIOD)
            for n in pushes:
                nodes[n].rpdo_pointers[0x6071].raw = 0
            after = {n: position(nodes[n]) for n in pushes}
            for n, permille in pushes.items():
                moved = after[n] - before[n]
                check(moved * permille > 0 and abs(moved) > 20,
                      f"joint {n}: torque {permille:+d} per mille moved {moved:+d} counts")
                check(abs(nodes[n].sdo[0x6064].raw - after[n]) < abs(moved) + 100000,
                      f"joint {n}: 0x6064 by SDO agrees with TPDO1")
            still = position(nodes[2])
            check(nodes[3].state == "OPERATION ENABLED", "node 3 still enabled")
            print(f"  (joint 2 with zero torque: position {still} counts)")
        finally:
            for node in nodes.values():
                node.rpdo[1].stop()
            net.sync.stop()
            notifier.stop()
            mon_bus.shutdown()
            net.disconnect()
        emu.remove_log()
    print("interop_cia402: python-canopen BaseNode402 drives six urcan drives: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())

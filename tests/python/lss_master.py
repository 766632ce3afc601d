#!/usr/bin/env python3
"""python-canopen's LSS master (`network.lss`, CiA 305) against urcan's LSS slaves
(`urcan emulate --unconfigured`) on a real vcan: six drives without a node-ID are found one by
one with `fast_scan`, each given the node-ID its serial number is meant for with
`configure_node_id` and the bit rate with `configure_bit_timing`, and told to
`store_configuration`; one of them is then addressed again with `send_switch_state_selective`
and asked for its address and node-ID. After an NMT reset communication (broadcast) every drive
sends its boot-up at the new node-ID and python-canopen's SDO client reads its 0x1018 identity
there; the emulator's state file (its non-volatile memory) holds what was stored, and an
emulator restarted with it boots the drives at those node-IDs by itself.

python-canopen's fastscan waits `LssMaster.RESPONSE_TIMEOUT` (0.5 s) for every silent step;
URCAN_LSS_PY_TIMEOUT overrides it. Run by scripts/vcan-tests.sh as `python3
tests/python/lss_master.py`; exit 0 = pass."""
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tomllib

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent / "lib"))
import canopen  # noqa: E402
from canopen import lss  # noqa: E402
from urcan_proc import IFACE, plant_args, urcan_bin  # noqa: E402

VENDOR, PRODUCT, REVISION = 0x00555243, 0x00000402, 0x00010000
# Serial number -> the node-ID it is to get; not in the order fastscan finds them (lowest first).
NODE_OF = {0x20: 1, 0x01: 2, 0x10: 3, 0x02: 4, 0x08: 5, 0x04: 6}
SERIALS = list(NODE_OF)


def check(cond, what):
    if not cond:
        raise AssertionError(what)
    print(f"  ok: {what}")


class Emulator:
    """`urcan emulate --unconfigured` for the length of a with-block, started and listening."""

    def __init__(self, state):
        self.args = [urcan_bin(), "emulate", "--iface", IFACE, *plant_args(), "--unconfigured",
                     "--serials", ",".join(f"0x{s:X}" for s in SERIALS), "--state", state]
        self.log = tempfile.NamedTemporaryFile(prefix="urcan-emulate-lss-", suffix=".log",
                                               delete=False)
        self.proc = None

    def output(self):
        return pathlib.Path(self.log.name).read_text(errors="replace")

    def __enter__(self):
        self.proc = subprocess.Popen(self.args, stdin=subprocess.DEVNULL, stdout=self.log,
                                     stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 30
        while "urcan emulate on" not in self.output():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.__exit__()
                raise RuntimeError(f"{' '.join(self.args)} did not start:\n{self.output()}")
            time.sleep(0.05)
        return self

    def stop(self):
        """SIGINT: the emulator's clean stop."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            self.proc.wait(timeout=20)
        return self.proc.returncode

    def __exit__(self, *exc):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)
        self.log.close()
        return False


class BootUps:
    """Records the boot-up messages (0x700 + node, one byte 0) of nodes 1-6."""

    def __init__(self, network):
        self.seen = {}
        self.lock = threading.Lock()
        for n in range(1, 7):
            network.subscribe(0x700 + n, self.on_message)

    def on_message(self, can_id, data, timestamp):
        if bytes(data) == b"\x00":
            with self.lock:
                self.seen.setdefault(can_id - 0x700, timestamp)

    def wait(self, nodes, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if all(n in self.seen for n in nodes):
                    return True
            time.sleep(0.05)
        return False


def main() -> int:
    tmp = tempfile.mkdtemp(prefix="urcan-lss-py-")
    state = os.path.join(tmp, "drives.toml")
    network = canopen.Network()
    network.connect(interface="socketcan", channel=IFACE)
    network.lss.RESPONSE_TIMEOUT = float(os.environ.get("URCAN_LSS_PY_TIMEOUT", "0.5"))
    boots = BootUps(network)
    try:
        with Emulator(state) as emu:
            time.sleep(1.0)
            check(not boots.seen, "unconfigured drives send no boot-up")

            # Find and configure one drive at a time.
            found = []
            t0 = time.monotonic()
            while True:
                network.lss.send_switch_state_global(network.lss.WAITING_STATE)
                ok, addr = network.lss.fast_scan()
                if not ok:
                    break
                check(addr[:3] == [VENDOR, PRODUCT, REVISION],
                      f"fast_scan found vendor/product/revision {[hex(a) for a in addr[:3]]}")
                serial = addr[3]
                check(serial in NODE_OF and serial not in found,
                      f"fast_scan found serial 0x{serial:08X}")
                found.append(serial)
                network.lss.configure_node_id(NODE_OF[serial])
                network.lss.configure_bit_timing(0)  # CiA 305 table 0, index 0: 1 Mbit/s
                network.lss.store_configuration()
                print(f"  serial 0x{serial:08X} -> node {NODE_OF[serial]}, stored")
                if len(found) > len(SERIALS):
                    raise AssertionError(f"fast_scan keeps finding drives: {found}")
            print(f"  fastscan of six drives: {time.monotonic() - t0:.1f} s")
            check(sorted(found) == sorted(SERIALS), "all six drives found")
            check(found == sorted(SERIALS), "found lowest serial first")

            # Switch state selective to one of them: its address parts and node-ID (still none
            # active: the new one takes effect at the reset).
            network.lss.send_switch_state_global(network.lss.WAITING_STATE)
            check(network.lss.send_switch_state_selective(VENDOR, PRODUCT, REVISION, 0x10),
                  "switch state selective to serial 0x10 answered")
            parts = [network.lss.inquire_lss_address(cs) for cs in
                     (lss.CS_INQUIRE_VENDOR_ID, lss.CS_INQUIRE_PRODUCT_CODE,
                      lss.CS_INQUIRE_REVISION_NUMBER, lss.CS_INQUIRE_SERIAL_NUMBER)]
            check(parts == [VENDOR, PRODUCT, REVISION, 0x10], f"inquire identity {parts}")
            nid = network.lss.inquire_node_id()
            check(nid == 0xFF, f"inquire node-ID before the reset = 0x{nid:02X} (none active)")
            network.lss.send_switch_state_global(network.lss.WAITING_STATE)

            # NMT reset communication to all: boot-ups at the new node-IDs, SDO at them.
            network.nmt.send_command(0x82)
            check(boots.wait(range(1, 7), 30),
                  f"boot-up of nodes 1-6 after the reset (seen {sorted(boots.seen)})")
            for serial, n in NODE_OF.items():
                node = network.add_node(n, canopen.ObjectDictionary())
                node.sdo.RESPONSE_TIMEOUT = 2.0
                ident = [int.from_bytes(node.sdo.upload(0x1018, s), "little") for s in (1, 2, 3, 4)]
                check(ident == [VENDOR, PRODUCT, REVISION, serial],
                      f"node {n}: SDO 0x1018 = {[hex(i) for i in ident]}")
            check(emu.stop() == 0, "emulator stopped cleanly")

        with open(state, "rb") as f:
            mem = tomllib.load(f)
        stored = {d["serial"]: (d["node_id"], d.get("bit_rate")) for d in mem.get("drive", [])}
        check(stored == {s: (n, 1_000_000) for s, n in NODE_OF.items()},
              f"the drives' memory (--state) holds {stored}")

        # Powered on again: they boot at the stored node-IDs without any LSS.
        boots.seen.clear()
        with Emulator(state):
            check(boots.wait(range(1, 7), 30), "boot-ups at the stored node-IDs after power-on")
            node = network.nodes[1]
            check(int.from_bytes(node.sdo.upload(0x1018, 4), "little") == 0x20,
                  "node 1 is serial 0x20 after the power cycle")
    finally:
        network.disconnect()
    print("lss_master: python-canopen's LSS master commissioned urcan's six drives")
    return 0


if __name__ == "__main__":
    sys.exit(main())

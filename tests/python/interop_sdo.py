#!/usr/bin/env python3
"""python-canopen's SDO client against urcan's SDO server (`urcan emulate`) on a real vcan:
expedited, segmented and block uploads and downloads, by index and by EDS name, with the
frames checked on the wire by a second python-can socket. Run by scripts/vcan-tests.sh (in the
guest where the kernel has no CAN); exits non-zero on the first failure."""
import pathlib
import struct
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent / "lib"))
import can  # noqa: E402
import canopen  # noqa: E402
from urcan_proc import EDS, IFACE, Emulator  # noqa: E402


def check(cond, what):
    if not cond:
        raise AssertionError(what)
    print(f"  ok: {what}")


def wire(mon: can.BusABC) -> list:
    """Every frame of node 1's SDO channel since the last call, as (id, bytes)."""
    out = []
    time.sleep(0.05)
    while (m := mon.recv(timeout=0.2)) is not None:
        out.append((m.arbitration_id, bytes(m.data)))
    return out


def main() -> int:
    with Emulator() as emu, can.Bus(
        interface="socketcan", channel=IFACE,
        can_filters=[{"can_id": 0x581, "can_mask": 0x7FF},
                     {"can_id": 0x601, "can_mask": 0x7FF}]) as mon:
        net = canopen.Network()
        net.connect(interface="socketcan", channel=IFACE)
        try:
            node = net.add_node(1, EDS)
            node.sdo.RESPONSE_TIMEOUT = 2.0  # generous under emulation
            node.nmt.wait_for_heartbeat(timeout=10)
            wire(mon)

            # Expedited uploads, raw and through the EDS.
            raw = node.sdo.upload(0x1000, 0)
            check(raw == struct.pack("<I", 0x00020192), f"upload 0x1000:00 = {raw.hex()}")
            check(node.sdo["Device type"].raw == 0x00020192, "sdo['Device type'] (EDS name)")
            ident = node.sdo["Identity object"]
            check(ident["Vendor-ID"].raw == 0x00555243, "0x1018:01 vendor id")
            check(ident[4].raw == 1, "0x1018:04 serial number = node id")
            check(wire(mon)[:2] == [(0x601, bytes.fromhex("4000100000000000")),
                                    (0x581, bytes.fromhex("4300100092010200"))],
                  "expedited upload on the wire")

            # Segmented upload: 17 bytes.
            name = node.sdo.upload(0x1008, 0)
            check(name == b"urcan joint drive", f"segmented upload 0x1008 = {name!r}")
            frames = wire(mon)
            check((0x581, bytes.fromhex("4108100011000000")) in frames,
                  "segmented initiate response, size 17")
            check(sum(1 for i, d in frames if i == 0x581 and d[0] & 0xE0 == 0) == 3,
                  "three upload segments")
            check(node.sdo["Manufacturer device name"].raw == "urcan joint drive",
                  "sdo['Manufacturer device name'].raw")

            # Expedited download of 0x6072 max torque, read back.
            node.sdo[0x6072].raw = 1234
            check(node.sdo.upload(0x6072, 0) == struct.pack("<H", 1234), "download 0x6072 = 1234")
            check((0x601, bytes.fromhex("2B726000D2040000")) in wire(mon),
                  "expedited download on the wire")

            # Segmented download (forced: the drive has no writable object longer than 4 bytes).
            node.sdo.download(0x6072, 0, struct.pack("<H", 1777), force_segment=True)
            frames = wire(mon)
            check((0x601, bytes.fromhex("2172600002000000")) in frames,
                  "segmented download initiate, size 2")
            check(any(i == 0x601 and d[0] == 0x0B and d[1:3] == struct.pack("<H", 1777)
                      for i, d in frames), "one download segment, c = 1, 5 bytes unused")
            check((0x581, bytes.fromhex("6072600000000000")) in frames
                  and any(i == 0x581 and d[0] == 0x20 for i, d in frames),
                  "server confirms initiate and segment")
            check(node.sdo[0x6072].raw == 1777, "segmented download 0x6072 = 1777 read back")

            # Block upload and block download.
            with node.sdo.open(0x1008, 0, "rb", block_transfer=True) as f:
                data = f.read()
            check(data == b"urcan joint drive", f"block upload 0x1008 = {data!r}")
            check(any(i == 0x581 and d[0] & 0xE1 == 0xC0 for i, d in wire(mon)),
                  "block upload response (scs 6) on the wire")
            with node.sdo.open(0x6072, 0, "wb", size=2, block_transfer=True) as f:
                f.write(struct.pack("<H", 1500))
            check(any(i == 0x601 and d[0] & 0xE1 == 0xC0 for i, d in wire(mon)),
                  "block download initiate on the wire")
            check(node.sdo[0x6072].raw == 1500, "block download 0x6072 = 1500 read back")

            # Aborts are the device's answer, with the right codes.
            for (idx, sub, code, what) in ((0x1234, 0, 0x06020000, "no such object"),
                                           (0x1018, 9, 0x06090011, "no such sub-index")):
                try:
                    node.sdo.upload(idx, sub)
                    check(False, f"upload 0x{idx:04X}:{sub} aborts")
                except canopen.SdoAbortedError as e:
                    check(e.code == code, f"0x{idx:04X}:{sub}: abort 0x{e.code:08X} ({what})")
            try:
                node.sdo.download(0x1008, 0, b"hello world")
                check(False, "writing the device name aborts")
            except canopen.SdoAbortedError as e:
                check(e.code == 0x06010002, f"write 0x1008: abort 0x{e.code:08X} (read-only)")
        finally:
            net.disconnect()
        emu.remove_log()
    print("interop_sdo: python-canopen SDO client against urcan emulate: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())

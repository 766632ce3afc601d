"""The Python CAN tools urcan must interoperate with work on this vcan: python-can sends and
receives over SocketCAN, cantools and canopen import. Run by scripts/vcan-tests.sh (which puts
the venv from scripts/deps.sh on PATH); exits non-zero on failure."""
import os
import sys
import time

import can
import canopen
import cantools

IFACE = os.environ.get("URCAN_VCAN", "vcan0")


def main() -> int:
    with can.Bus(interface="socketcan", channel=IFACE) as rx, can.Bus(
        interface="socketcan", channel=IFACE
    ) as tx:
        sent = can.Message(arbitration_id=0x701, data=[0x05], is_extended_id=False)
        tx.send(sent)
        deadline = time.monotonic() + 10.0
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                print(f"python-can: no frame 701#05 on {IFACE} within 10 s", file=sys.stderr)
                return 1
            msg = rx.recv(timeout=left)
            if msg is not None and msg.arbitration_id == 0x701 and bytes(msg.data) == b"\x05":
                break
    print(
        f"python-can {can.__version__}, canopen {canopen.__version__}, "
        f"cantools {cantools.__version__}: frame 701#05 round trip on {IFACE} ok"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

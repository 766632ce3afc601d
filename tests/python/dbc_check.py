#!/usr/bin/env python3
"""Checks dbc/urcan.dbc with cantools: strict load, then decoding of hand-written candump lines.

Needs only python3 and cantools (`pip install cantools`), no CAN interface: the candump text
is embedded below and parsed with cantools' own candump log reader, the same code that
`candump vcan0 | python3 -m cantools decode dbc/urcan.dbc` runs. Exits non-zero on the
first class of mismatch, printing every mismatch found.
"""

import io
import math
import pathlib
import subprocess
import sys

import cantools
from cantools.logreader import Parser

ROOT = pathlib.Path(__file__).resolve().parents[2]
DBC = ROOT / "dbc" / "urcan.dbc"

# candump lines, in the three formats candump prints, with the values a person would expect.
CASES = [
    # TPDO1 joint 1: 131072 counts = one motor revolution, 500 per mille of 8 A, -1234 * 0.01 N*m.
    ("(1734200000.123456) vcan0 181#00000200F4012EFB", "TPDO1_J1",
     {"MotorPosition": 2 * math.pi, "CurrentActual": 4.0, "JointTorque": -12.34}),
    # Same bytes on joint 4: rated current 3 A.
    ("  vcan0  184   [8]  00 00 02 00 F4 01 2E FB", "TPDO1_J4",
     {"MotorPosition": 2 * math.pi, "CurrentActual": 1.5, "JointTorque": -12.34}),
    # Negative position: -65536 counts = -pi.
    ("(1734200000.123456)  vcan0  183   [8]  00 00 FF FF 0C FE 00 00", "TPDO1_J3",
     {"MotorPosition": -math.pi, "CurrentActual": -4.0, "JointTorque": 0.0}),
    # RPDO1 joint 2: controlword 0x000F (enable operation), 1000 per mille = rated 0.72 N*m.
    ("(1734200000.123456) vcan0 202#0F00E803", "RPDO1_J2",
     {"Controlword": 0x000F, "TargetTorque": 0.72}),
    # RPDO1 joint 5: -500 per mille of 0.18 N*m.
    ("(1734200000.123456) vcan0 205#06000CFE", "RPDO1_J5",
     {"Controlword": 0x0006, "TargetTorque": -0.09}),
    # TPDO2 joint 6: statusword 0x0637 (operation enabled), mode 10 = CST, no error.
    ("(1734200000.123456) vcan0 286#37060A0000", "TPDO2_J6",
     {"Statusword": 0x0637, "ModesOfOperationDisplay": "CST", "ErrorCode": "NoError"}),
    # NMT: start all nodes; reset node 3.
    ("(1734200000.123456) vcan0 000#0100", "NMT",
     {"NMT_Command": "Start", "NMT_TargetNode": 0}),
    ("  vcan0  000   [2]  81 03", "NMT", {"NMT_Command": "ResetNode", "NMT_TargetNode": 3}),
    # SYNC: no data.
    ("(1734200000.123456) vcan0 080#", "SYNC", {}),
    # Heartbeats: boot-up and operational.
    ("(1734200000.123456) vcan0 701#00", "Heartbeat_J1", {"NMT_State": "BootUp"}),
    ("(1734200000.123456) vcan0 706#7F", "Heartbeat_J6", {"NMT_State": "PreOperational"}),
    # EMCY joint 2: over-current, error register 0x03, manufacturer bytes 01 02 03 04 05.
    ("(1734200000.123456) vcan0 082#1023030102030405", "EMCY_J2",
     {"EMCY_ErrorCode": "OverCurrent", "EMCY_ErrorRegister": 3,
      "EMCY_ManufacturerData": 0x0504030201}),
    ("(1734200000.123456) vcan0 085#3081000000000000", "EMCY_J5",
     {"EMCY_ErrorCode": "HeartbeatOrLifeGuard", "EMCY_ErrorRegister": 0}),
    # SDO upload request to node 1 for the statusword 0x6041:00, and the answer from node 1.
    ("(1734200000.123456) vcan0 601#4041600000000000", "SDO_Rx_J1",
     {"SDO_Command": 0x40, "SDO_Index": 0x6041, "SDO_SubIndex": 0, "SDO_Data": 0}),
    ("(1734200000.123456) vcan0 581#4B41600037060000", "SDO_Tx_J1",
     {"SDO_Command": 0x4B, "SDO_Index": 0x6041, "SDO_SubIndex": 0, "SDO_Data": 0x0637}),
]

EXPECTED = {
    # name prefix: (base id, length)
    "EMCY": (0x080, 8), "TPDO1": (0x180, 8), "RPDO1": (0x200, 4), "TPDO2": (0x280, 5),
    "SDO_Tx": (0x580, 8), "SDO_Rx": (0x600, 8), "Heartbeat": (0x700, 1),
}


def close(a, b):
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)


def main():
    problems = []
    db = cantools.database.load_file(str(DBC), strict=True)

    for prefix, (base, length) in EXPECTED.items():
        for n in range(1, 7):
            name = f"{prefix}_J{n}"
            try:
                m = db.get_message_by_name(name)
            except KeyError:
                problems.append(f"{name}: missing")
                continue
            if m.frame_id != base + n or m.length != length:
                problems.append(f"{name}: id 0x{m.frame_id:03X} length {m.length}, "
                                f"expected 0x{base + n:03X} length {length}")
    for name, fid, length in (("NMT", 0x000, 2), ("SYNC", 0x080, 0)):
        m = db.get_message_by_name(name)
        if m.frame_id != fid or m.length != length:
            problems.append(f"{name}: id 0x{m.frame_id:03X} length {m.length}")

    for line, want_msg, want in CASES:
        # One parser per line: cantools picks the log format from the first line it sees.
        parsed = list(Parser(io.StringIO(line + "\n")).iterlines(keep_unknowns=True))
        frame = parsed[0][1] if parsed else None
        if frame is None:
            problems.append(f"{line!r}: cantools could not parse the candump line")
            continue
        msg = db.get_message_by_frame_id(frame.frame_id)
        if msg.name != want_msg:
            problems.append(f"{line!r}: decoded as {msg.name}, expected {want_msg}")
            continue
        got = db.decode_message(frame.frame_id, frame.data)
        for sig, value in want.items():
            g = got.get(sig)
            if isinstance(value, str):
                ok = str(g) == value
            else:
                ok = isinstance(g, (int, float)) and close(float(g), float(value))
            if not ok:
                problems.append(f"{line!r}: {sig} = {g!r}, expected {value!r}")

    # The CLI path people use, including the zero-length SYNC.
    cli = subprocess.run([sys.executable, "-m", "cantools", "decode", str(DBC)],
                         input="(1734200000.123456) vcan0 080#\n", capture_output=True,
                         text=True, check=False)
    if cli.returncode != 0 or "SYNC(" not in cli.stdout:
        problems.append(f"cantools decode of '080#' failed: {cli.stdout!r} {cli.stderr!r}")

    gen = subprocess.run([sys.executable, str(ROOT / "dbc" / "generate.py"), "--check"],
                         check=False)
    if gen.returncode != 0:
        problems.append("dbc/urcan.dbc differs from dbc/generate.py's output: regenerate it")

    for p in problems:
        print("FAIL:", p)
    print(f"dbc_check: {len(CASES)} lines decoded, {len(db.messages)} messages, "
          f"{len(problems)} problem(s)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())

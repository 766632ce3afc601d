#!/usr/bin/env python3
"""Writes dbc/urcan.dbc: every frame urcan puts on the bus, for drives (nodes) 1-6.

The DBC is generated because the six nodes repeat the same messages with per-joint scale
factors; one table here is easier to keep right than 48 hand-edited messages. Run
`python3 dbc/generate.py` after changing it; tests/python/dbc_check.py fails when the
committed DBC and this script disagree.

Units are physical (SI at the motor shaft or link, as the signal comment says), with
factors taken from the default UR5 configuration (config/ur5.toml): rated torque 0.72 N*m
(joints 1-3) / 0.18 N*m (joints 4-6), rated current 8 A / 3 A, 131072 encoder counts per
motor revolution, joint torque in 0.01 N*m.
"""

import math
import pathlib
import sys

NODES = range(1, 7)
DRIVES = [f"Drive{n}" for n in NODES]
ALL_DRIVES = ",".join(DRIVES)

RATED_TORQUE_NM = {1: 0.72, 2: 0.72, 3: 0.72, 4: 0.18, 5: 0.18, 6: 0.18}
RATED_CURRENT_A = {1: 8.0, 2: 8.0, 3: 8.0, 4: 3.0, 5: 3.0, 6: 3.0}
COUNTS_PER_REV = 131072

NMT_COMMANDS = {
    1: "Start",
    2: "Stop",
    128: "EnterPreOperational",
    129: "ResetNode",
    130: "ResetCommunication",
}
NMT_STATES = {0: "BootUp", 4: "Stopped", 5: "Operational", 127: "PreOperational"}
# CiA 301 / CiA 402 emergency error codes urcan's drives use, plus the common neighbours.
EMCY_CODES = {
    0x0000: "NoError",
    0x1000: "GenericError",
    0x2310: "OverCurrent",
    0x3210: "DcLinkOverVoltage",
    0x3220: "DcLinkUnderVoltage",
    0x4210: "OverTemperature",
    0x5000: "DeviceHardware",
    0x6100: "InternalSoftware",
    0x7300: "Sensor",
    0x8110: "CanOverrun",
    0x8120: "CanErrorPassive",
    0x8130: "HeartbeatOrLifeGuard",
    0x8140: "RecoveredFromBusOff",
    0x8210: "PdoLength",
    0x8220: "PdoLengthExceeded",
    0x8611: "FollowingError",
    0xFF00: "ManufacturerSpecific",
}
MODES = {8: "CSP", 9: "CSV", 10: "CST"}


def num(x):
    """Shortest text that round-trips the float (so 2*pi/131072 keeps all its digits)."""
    r = repr(float(x))
    return r[:-2] if r.endswith(".0") else r


def limit(x):
    """Range limits need no more than 15 significant digits."""
    return format(float(x), ".15g")


class Sig:
    def __init__(self, name, start, size, signed, factor=1, unit="", comment="", choices=None,
                 receivers=ALL_DRIVES):
        self.name, self.start, self.size, self.signed = name, start, size, signed
        self.factor, self.unit, self.comment = factor, unit, comment
        self.choices, self.receivers = choices, receivers

    def line(self):
        if self.signed:
            lo, hi = -(2 ** (self.size - 1)), 2 ** (self.size - 1) - 1
        else:
            lo, hi = 0, 2 ** self.size - 1
        mn, mx = lo * self.factor, hi * self.factor
        sign = "-" if self.signed else "+"
        return (f' SG_ {self.name} : {self.start}|{self.size}@1{sign} ({num(self.factor)},0) '
                f'[{limit(mn)}|{limit(mx)}] "{self.unit}" {self.receivers}')


class Msg:
    def __init__(self, can_id, name, length, sender, comment, sigs, cycle_ms=None):
        self.can_id, self.name, self.length, self.sender = can_id, name, length, sender
        self.comment, self.sigs, self.cycle_ms = comment, sigs, cycle_ms


def messages():
    out = [
        Msg(0x000, "NMT", 2, "Master",
            "NMT module control (CiA 301): the master starts, stops and resets nodes.",
            [Sig("NMT_Command", 0, 8, False, comment="NMT command specifier.",
                 choices=NMT_COMMANDS),
             Sig("NMT_TargetNode", 8, 8, False, comment="Node id addressed; 0 = all nodes.")]),
        # SYNC carries no data in urcan (no counter, object 0x1019 = 0).
        Msg(0x080, "SYNC", 0, "Master",
            "SYNC (CiA 301, COB-ID object 0x1005): paces the cyclic PDOs; period object 0x1006.",
            [], cycle_ms=2),
    ]
    for n in NODES:
        drive = f"Drive{n}"
        jt = f"J{n}"
        # Per mille of rated; rounded so 0.72/1000 is written 0.00072, not 0.0007199999999999999.
        tq = round(RATED_TORQUE_NM[n] / 1000.0, 12)
        cur = round(RATED_CURRENT_A[n] / 1000.0, 12)
        out += [
            Msg(0x080 + n, f"EMCY_{jt}", 8, drive,
                f"Emergency of drive {n} (CiA 301, COB-ID object 0x1014).",
                [Sig("EMCY_ErrorCode", 0, 16, False, receivers="Master",
                     comment="Emergency error code (CiA 301 / CiA 402); also in 0x603F.",
                     choices=EMCY_CODES),
                 Sig("EMCY_ErrorRegister", 16, 8, False, receivers="Master",
                     comment="Error register, object 0x1001."),
                 Sig("EMCY_ManufacturerData", 24, 40, False, receivers="Master",
                     comment="Manufacturer-specific error field (5 bytes).")]),
            Msg(0x180 + n, f"TPDO1_{jt}", 8, drive,
                f"TPDO1 of drive {n} (mapping 0x1A00), sent on every SYNC: state sampled at SYNC.",
                [Sig("MotorPosition", 0, 32, True, 2 * math.pi / COUNTS_PER_REV, "rad",
                     receivers="Master",
                     comment=f"Position actual value 0x6064, motor shaft; {COUNTS_PER_REV} counts "
                             "per revolution."),
                 Sig("CurrentActual", 32, 16, True, cur, "A", receivers="Master",
                     comment=f"Current actual value 0x6078 (per mille of rated current 0x6075 = "
                             f"{RATED_CURRENT_A[n]:g} A): measured q-axis current."),
                 Sig("JointTorque", 48, 16, True, 0.01, "Nm", receivers="Master",
                     comment="Joint torque sensor, manufacturer object 0x2000, link side, "
                             "0.01 N*m per bit.")],
                cycle_ms=2),
            Msg(0x200 + n, f"RPDO1_{jt}", 4, "Master",
                f"RPDO1 of drive {n} (mapping 0x1600), synchronous: applied from the next SYNC.",
                [Sig("Controlword", 0, 16, False, receivers=drive,
                     comment="Controlword 0x6040 (CiA 402 state machine)."),
                 Sig("TargetTorque", 16, 16, True, tq, "Nm", receivers=drive,
                     comment=f"Target torque 0x6071 (per mille of rated torque 0x6076 = "
                             f"{RATED_TORQUE_NM[n]:g} N*m), motor side.")],
                cycle_ms=2),
            Msg(0x280 + n, f"TPDO2_{jt}", 5, drive,
                f"TPDO2 of drive {n} (mapping 0x1A01), event-driven (type 255) with inhibit time.",
                [Sig("Statusword", 0, 16, False, receivers="Master",
                     comment="Statusword 0x6041 (CiA 402 state)."),
                 Sig("ModesOfOperationDisplay", 16, 8, True, receivers="Master",
                     comment="Modes of operation display 0x6061.", choices=MODES),
                 Sig("ErrorCode", 24, 16, False, receivers="Master",
                     comment="Error code 0x603F (same codes as EMCY).", choices=EMCY_CODES)]),
            Msg(0x580 + n, f"SDO_Tx_{jt}", 8, drive,
                f"SDO server-to-client of drive {n} (object 0x1200): responses, raw.",
                [Sig("SDO_Command", 0, 8, False, receivers="Master",
                     comment="SDO command specifier byte."),
                 Sig("SDO_Index", 8, 16, False, receivers="Master", comment="Object index."),
                 Sig("SDO_SubIndex", 24, 8, False, receivers="Master", comment="Sub-index."),
                 Sig("SDO_Data", 32, 32, False, receivers="Master",
                     comment="Expedited data or abort code, raw.")]),
            Msg(0x600 + n, f"SDO_Rx_{jt}", 8, "Master",
                f"SDO client-to-server to drive {n} (object 0x1200): requests, raw.",
                [Sig("SDO_Command", 0, 8, False, receivers=drive,
                     comment="SDO command specifier byte."),
                 Sig("SDO_Index", 8, 16, False, receivers=drive, comment="Object index."),
                 Sig("SDO_SubIndex", 24, 8, False, receivers=drive, comment="Sub-index."),
                 Sig("SDO_Data", 32, 32, False, receivers=drive,
                     comment="Expedited data, raw.")]),
            Msg(0x700 + n, f"Heartbeat_{jt}", 1, drive,
                f"Heartbeat of drive {n} (producer time 0x1017); boot-up is state 0.",
                [Sig("NMT_State", 0, 8, False, receivers="Master", comment="NMT state.",
                     choices=NMT_STATES)]),
        ]
    return out


def render():
    msgs = messages()
    lines = [
        'VERSION "urcan 0.1"',
        "",
        "NS_ :",
        "\tCM_",
        "\tBA_DEF_",
        "\tBA_",
        "\tVAL_",
        "\tBA_DEF_DEF_",
        "",
        "BS_:",
        "",
        "BU_: Master " + " ".join(DRIVES),
        "",
    ]
    for m in msgs:
        lines.append(f"BO_ {m.can_id} {m.name}: {m.length} {m.sender}")
        lines += [s.line() for s in m.sigs]
        lines.append("")
    lines.append('CM_ "urcan: CANopen master and six CiA 402 drives. Generated by dbc/generate.py; '
                 'little-endian (Intel) signals, physical units from the default UR5 config.";')
    lines.append('CM_ BU_ Master "urcan bridge: NMT master, SYNC producer, SDO client.";')
    for d in DRIVES:
        lines.append(f'CM_ BU_ {d} "CiA 402 drive, node id {d[5:]}.";')
    for m in msgs:
        lines.append(f'CM_ BO_ {m.can_id} "{m.comment}";')
        for s in m.sigs:
            if s.comment:
                lines.append(f'CM_ SG_ {m.can_id} {s.name} "{s.comment}";')
    lines.append('BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;')
    lines.append('BA_DEF_DEF_ "GenMsgCycleTime" 0;')
    for m in msgs:
        if m.cycle_ms:
            lines.append(f'BA_ "GenMsgCycleTime" BO_ {m.can_id} {m.cycle_ms};')
    for m in msgs:
        for s in m.sigs:
            if s.choices:
                vals = " ".join(f'{k} "{v}"' for k, v in sorted(s.choices.items(), reverse=True))
                lines.append(f"VAL_ {m.can_id} {s.name} {vals} ;")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    path = pathlib.Path(__file__).with_name("urcan.dbc")
    text = render()
    if "--check" in sys.argv:
        sys.exit(0 if path.read_text() == text else 1)
    path.write_text(text)
    print(f"wrote {path}")

"""urcan's master against six drives it did not write, each described by a third-party EDS: for
every CiA 402 drive EDS under tests/fixtures/eds/, six python-canopen LocalNodes built from it
(tests/python/lib/localnode.py) are nodes 1-6, and `urcan run --controller pd-drive --pace bus`
(the config's `[drive] eds` naming that file) must boot them, configure them, enable them in
cyclic synchronous position mode, run and stop them cleanly.

From a candump log of the run (`candump -L` on the interface), for each file:
- every SDO download (initiate, expedited or segmented) targets an object the EDS lists as
  writable (AccessType rw, wo, rww or rwr);
- every object written into a PDO mapping parameter (0x1600-0x17FF, 0x1A00-0x1BFF, sub 1..) is
  one the EDS marks PDOMapping=1;
- no SDO abort, from either side.

The LocalNodes enforce the EDS's access rights themselves (python-canopen's SDO server aborts a
write to an object the EDS does not list as writable), so a plan that asked for too much would
show up twice: as an abort and as a download the log check names.

Where a file's [DeviceInfo] contradicts its own 0x1018 DefaultValue, urcan refuses it until the
config names the identity (`[drive] vendor_id`, `product_code`, `revision`); the config here then
names what the LocalNode reports, the DefaultValue, as a user names what `urcan scan` read.

Run by scripts/vcan-tests.sh as `python3 tests/python/localnode_eds.py`; exit 0 = pass. Finds
urcan at $URCAN_BIN, else $CARGO_TARGET_DIR (or target)/release/urcan.
`--eds FILE [--eds FILE ...]` runs only those files (any CiA 402 drive EDS, not only the
fixtures); `--serve FILE 1,2,...` serves only the LocalNodes (for tests/vcan_*.rs).
"""
import glob
import json
import os
import re
import subprocess
import sys
import tempfile
import time
import tomllib

import canopen

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "lib"))
import localnode  # noqa: E402
from urcan_proc import urcan_bin  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
IFACE = os.environ.get("URCAN_VCAN", "vcan0")
IN_GUEST = os.environ.get("URCAN_IN_GUEST") == "1"
# Python answers every SYNC for six drives here: 50 ms in the TCG guest, 20 ms elsewhere.
SYNC_US = int(os.environ.get("URCAN_LOCALNODE_SYNC_US", "50000" if IN_GUEST else "20000"))
RUN_S = 5.0
FIXTURES = os.path.join(ROOT, "tests", "fixtures", "eds")
TAG = "localnode_eds"


def var_of(od, index, sub):
    """The EDS entry (index, sub) as python-canopen read it, or None."""
    if index not in od:
        return None
    obj = od[index]
    if hasattr(obj, "subindices"):
        return obj.subindices.get(sub)
    return obj if sub == 0 else None


def drive_eds_files(urcan):
    """The CiA 402 drive descriptions among the fixtures: those with a controlword, a statusword,
    a position actual value and a target position (CSP), which urcan reads (`urcan emulate --eds
    FILE --check`: a fixture kept for the reader's error messages, tests/fixtures/eds/SOURCE.md,
    is left out and said so)."""
    found = []
    for path in sorted(glob.glob(os.path.join(FIXTURES, "*.eds"))):
        r = subprocess.run([urcan, "emulate", "--eds", path, "--check"], capture_output=True,
                           text=True, stdin=subprocess.DEVNULL)
        if r.returncode != 0:
            print(f"{TAG}: {os.path.relpath(path, ROOT)} skipped: urcan: {r.stderr.strip()}")
            continue
        try:
            od = canopen.objectdictionary.import_od(path, 1)
        except Exception as e:  # not every fixture is meant to load (bad files for the reader)
            print(f"{TAG}: {os.path.relpath(path, ROOT)} skipped: python-canopen: {e}")
            continue
        if all(var_of(od, i, 0) is not None for i in (0x6040, 0x6041, 0x6064, 0x607A)):
            found.append(path)
        else:
            print(f"{TAG}: {os.path.relpath(path, ROOT)} skipped: not a CiA 402 CSP drive")
    return found


def identity_keys(od):
    """The `[drive]` identity keys for an EDS whose [DeviceInfo] contradicts its 0x1018
    DefaultValue: the value the drive (the LocalNode) reports."""
    info = od.device_information
    keys = []
    for sub, key, named in ((1, "vendor_id", info.vendor_number),
                            (2, "product_code", info.product_number),
                            (3, "revision", info.revision_number)):
        var = var_of(od, 0x1018, sub)
        default = var.default if var is not None else None
        if named is not None and default is not None and int(default) != int(named):
            keys.append(f"{key} = {int(default)}")
    return keys


def config_file(tmp, eds):
    """config/ur5.toml at SYNC_US with every joint's drive described by `eds`."""
    with open(os.path.join(ROOT, "config", "ur5.toml")) as f:
        base = f.read()
    od = canopen.objectdictionary.import_od(eds, 1)
    line = "\n".join([f"eds = {json.dumps(os.path.abspath(eds))}"] + identity_keys(od))
    if re.search(r"(?m)^\[drive\]\s*$", base):
        base = re.sub(r"(?m)^(\[drive\]\s*\n(?:(?!\[).*\n)*?)eds\s*=.*$", lambda m: m.group(1) + line,
                      base)
        if line not in base:
            base = re.sub(r"(?m)^\[drive\]\s*$", "[drive]\n" + line, base)
    else:
        base += f"\n[drive]\n{line}\n"
    if re.search(r"(?m)^\[bus\]\s*$", base):
        base = re.sub(r"(?m)^\[bus\]\s*$", f"[bus]\nsync_period_us = {SYNC_US}", base)
    else:
        base += f"\n[bus]\nsync_period_us = {SYNC_US}\n"
    p = os.path.join(tmp, "localnode_eds.toml")
    with open(p, "w") as f:
        f.write(base)
    return p


def parse_candump(path):
    """(cob_id, data bytes) of every frame of a `candump -L` log."""
    frames = []
    for line in open(path):
        parts = line.split()
        if len(parts) < 3 or "#" not in parts[2]:
            continue
        cob, data = parts[2].split("#", 1)
        if data.startswith("R"):
            continue
        frames.append((int(cob, 16), bytes.fromhex(data)))
    return frames


def check_log(frames, od, name):
    """The SDO and mapping rules above over a candump log; returns (problems, figures)."""
    problems = []
    downloads = mapped = 0
    for cob, d in frames:
        if 0x581 <= cob <= 0x5FF or 0x601 <= cob <= 0x67F:
            if d and d[0] == 0x80:
                code = int.from_bytes(d[4:8], "little") if len(d) >= 8 else None
                index = int.from_bytes(d[1:3], "little") if len(d) >= 4 else None
                sub = d[3] if len(d) >= 4 else None
                side = "drive" if cob < 0x600 else "master"
                problems.append(f"SDO abort from the {side} (node {cob & 0x7F}): "
                                f"0x{index:04X}:{sub} code 0x{code:08X}" if code is not None
                                else f"SDO abort frame {cob:03X}#{d.hex()}")
                continue
        if not (0x601 <= cob <= 0x67F) or len(d) < 4:
            continue
        ccs = d[0] >> 5
        if ccs not in (1, 6):  # initiate download, block download
            continue
        index, sub = int.from_bytes(d[1:3], "little"), d[3]
        downloads += 1
        var = var_of(od, index, sub)
        if var is None:
            problems.append(f"SDO download to 0x{index:04X}:{sub}, which {name} does not list")
            continue
        if not var.writable:
            problems.append(f"SDO download to 0x{index:04X}:{sub} ({var.name}), "
                            f"AccessType {var.access_type} in {name}")
        expedited = ccs == 1 and d[0] & 0x02
        if expedited and (0x1600 <= index <= 0x17FF or 0x1A00 <= index <= 0x1BFF) and sub >= 1:
            unused = (d[0] >> 2) & 0x03 if d[0] & 0x01 else 0
            value = int.from_bytes(d[4 : 8 - unused], "little")
            if value == 0:
                continue
            mi, ms = value >> 16, (value >> 8) & 0xFF
            mapped += 1
            target = var_of(od, mi, ms)
            if target is None:
                problems.append(f"0x{index:04X}:{sub} maps 0x{mi:04X}:{ms}, absent from {name}")
            elif not target.pdo_mappable:
                problems.append(f"0x{index:04X}:{sub} maps 0x{mi:04X}:{ms} ({target.name}), "
                                f"PDOMapping=0 in {name}")
    if downloads == 0:
        problems.append("the log has no SDO download at all (was the master on the bus?)")
    if mapped == 0:
        problems.append("the log has no PDO mapping write (the master maps every drive's PDOs)")
    return problems, (downloads, mapped)


def wait_for(path, text, proc, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if os.path.exists(path) and text in open(path, errors="replace").read():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.05)
    return False


def check(eds, urcan):
    name = os.path.relpath(eds, ROOT)
    tmp = tempfile.mkdtemp(prefix="urcan-localnode-eds-")
    cfg = config_file(tmp, eds)
    od = canopen.objectdictionary.import_od(eds, 1)
    dump_path = os.path.join(tmp, "run.candump")
    dump = subprocess.Popen(["candump", "-L", IFACE], stdout=open(dump_path, "w"),
                            stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    network = canopen.Network()
    network.connect(interface="socketcan", channel=IFACE)
    drives = []
    procs = [dump]
    try:
        # Time for candump to open its socket before the first boot-up.
        time.sleep(0.5)
        with open(cfg, "rb") as f:
            joints = tomllib.load(f)["joints"]
        drives = [localnode.Drive(network, n, eds, TAG, joints[n - 1]) for n in range(1, 7)]
        for d in drives:
            d.power_on()
        run_out, run_err = os.path.join(tmp, "run.out"), os.path.join(tmp, "run.err")
        run = subprocess.Popen(
            [urcan, "run", "--iface", IFACE, "--config", cfg, "--controller", "pd-drive",
             "--duration", str(RUN_S), "--pace", "bus", "--json", "--no-socket"],
            stdout=open(run_out, "w"), stderr=open(run_err, "w"), stdin=subprocess.DEVNULL,
        )
        procs.append(run)
        try:
            rc = run.wait(timeout=600)
        except subprocess.TimeoutExpired:
            rc = None
        time.sleep(0.5)  # the last frames into candump's log
        dump.send_signal(2)
        dump.wait(timeout=10)
        err, out = open(run_err).read(), open(run_out).read()
        report = None
        for line in out.splitlines():
            if line.startswith("{"):
                report = json.loads(line)
        problems = []
        for n in range(1, 7):
            if f"node {n}: configured and verified" not in err:
                problems.append(f"urcan did not configure and verify node {n}")
        if "controller running" not in err:
            problems.append("the bridge never reached Running")
        if rc != 0:
            problems.append(f"urcan run exited with {rc}")
        missing_ok = 10 if IN_GUEST else 0
        if report is None or report.get("tpdo_missing", 1 << 30) > missing_ok or report.get("fault"):
            problems.append(f"report: {report}")
        for d in drives:
            if not d.reached_oe:
                problems.append(f"LocalNode {d.id} never reached Operation enabled")
            elif localnode.CSP not in d.oe_modes:
                problems.append(f"LocalNode {d.id} was enabled in mode(s) {sorted(d.oe_modes)}, "
                                f"not CSP (8)")
            if d.sw == localnode.OE:
                problems.append(f"LocalNode {d.id} was left in Operation enabled")
        log_problems, (downloads, mapped) = check_log(parse_candump(dump_path), od, name)
        problems += log_problems
        print(f"{TAG}: {name} at {SYNC_US} us SYNC: {downloads} SDO downloads ({mapped} mapping "
              f"entries) in the log; "
              + "; ".join(f"node {d.id}: {d.bootups} boot-up(s), {d.syncs} SYNCs, final "
                          f"statusword 0x{d.sw:04X}, NMT {d.node.nmt.state}" for d in drives)
              + f"; urcan run exit {rc}, report {report}")
        if problems:
            print("---- urcan run stderr ----\n" + err[-6000:], file=sys.stderr)
        return [f"{name}: {p}" for p in problems]
    finally:
        for d in drives:
            d.stop.set()
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
        network.disconnect()


def main():
    if len(sys.argv) == 4 and sys.argv[1] == "--serve":
        return localnode.serve([int(x) for x in sys.argv[3].split(",")], sys.argv[2], IFACE, TAG)
    urcan = urcan_bin()
    args = sys.argv[1:]
    if args:
        if len(args) % 2 or any(a != "--eds" for a in args[::2]):
            print(f"{TAG}: usage: localnode_eds.py [--eds FILE]... | --serve FILE IDS",
                  file=sys.stderr)
            return 2
        files = [os.path.abspath(f) for f in args[1::2]]
        for f in files:
            if not os.path.isfile(f):
                print(f"{TAG}: FAILED: --eds {f}: no such file", file=sys.stderr)
                return 1
    else:
        files = drive_eds_files(urcan)
    if not files:
        print(f"{TAG}: FAILED: no CiA 402 drive EDS under {FIXTURES}", file=sys.stderr)
        return 1
    problems = []
    for eds in files:
        problems += check(eds, urcan)
    for p in problems:
        print(f"{TAG}: FAILED: {p}", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""The cycle's figures with and without a stalled Zenoh subscriber (a benchmark, not a test):
runs `urcan demo --serve --zenoh --duration SECONDS --json` twice on 127.0.0.1 — once with no
subscriber, once with a Python `eclipse-zenoh` subscriber to every topic whose callback never
returns after its first sample (it reads nothing more: the link backs up) — and prints each
run's cycles, missing TPDOs and SYNC lateness p50/p99/max.

    .cache/venv/bin/python scripts/zenoh-stall.py [SECONDS] [--bin PATH]
"""

import argparse
import json
import os
import pathlib
import socket
import subprocess
import sys
import tempfile
import threading
import time

import zenoh

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "python" / "lib"))
from urcan_proc import urcan_bin  # noqa: E402


def run(binary, seconds, stall):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ep = f"tcp/127.0.0.1:{port}"
    release = threading.Event()
    with tempfile.TemporaryDirectory(prefix="urcan-zstall-") as tmp:
        proc = subprocess.Popen(
            [binary, "demo", "--serve", "--socket", os.path.join(tmp, "s"), "--zenoh",
             "--zenoh-listen", ep, "--duration", str(seconds), "--json"],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        session = None
        stalled = threading.Event()
        if stall:
            conf = zenoh.Config()
            conf.insert_json5("mode", '"client"')
            conf.insert_json5("connect/endpoints", f'["{ep}"]')
            conf.insert_json5("scouting/multicast/enabled", "false")
            deadline = time.monotonic() + 60
            while True:
                try:
                    session = zenoh.open(conf)
                    break
                except zenoh.ZError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.2)

            def on_sample(_):
                stalled.set()
                release.wait()  # never returns before the run ends: nothing more is read

            session.declare_subscriber("**", on_sample)
        out, _ = proc.communicate(timeout=seconds + 120)
        release.set()
        if session is not None:
            session.close()
    r = json.loads(out.decode().strip().splitlines()[-1])
    lat = r["sync_lateness_us"]
    print(f"{'stalled subscriber' if stall else 'no subscriber':>18}: {r['cycles']} cycles, "
          f"{r['tpdo_missing']} TPDOs missing, {r['tpdo_late']} late; SYNC lateness p50 "
          f"{lat['p50']:.0f} us p99 {lat['p99']:.0f} us max {lat['max']:.0f} us"
          + ("" if not stall or stalled.is_set() else " (the subscriber never got a sample)"))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("seconds", type=float, nargs="?", default=20.0)
    ap.add_argument("--bin", default=None)
    a = ap.parse_args()
    binary = a.bin or urcan_bin()
    run(binary, a.seconds, stall=False)
    run(binary, a.seconds, stall=True)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Publish-to-receive latency and rate of `/joint_states` over Zenoh on loopback (a benchmark,
not a test): starts `urcan demo --serve --zenoh` on a free port of 127.0.0.1, subscribes with
the Python `eclipse-zenoh` package for SECONDS, and prints the samples' rate and the latency
from each sample's source timestamp (rmw_zenoh's attachment: the wall clock when the bridge
put it) to its arrival here, p50/p99/max. Both ends read the same host clock.

    .cache/venv/bin/python scripts/zenoh-latency.py [SECONDS] [--rate HZ] [--bin PATH]
"""

import argparse
import os
import pathlib
import socket
import struct
import subprocess
import sys
import tempfile
import time

import zenoh

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "python" / "lib"))
from urcan_proc import urcan_bin  # noqa: E402


def pct(xs, p):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(p / 100 * (len(xs) - 1))))]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("seconds", type=float, nargs="?", default=10.0)
    ap.add_argument("--rate", type=float, default=100.0, help="--joint-states-rate")
    ap.add_argument("--bin", default=None)
    a = ap.parse_args()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ep = f"tcp/127.0.0.1:{port}"
    with tempfile.TemporaryDirectory(prefix="urcan-zlat-") as tmp:
        proc = subprocess.Popen(
            [a.bin or urcan_bin(), "demo", "--serve", "--socket", os.path.join(tmp, "s"),
             "--zenoh", "--zenoh-listen", ep, "--joint-states-rate", str(a.rate)],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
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
                    time.sleep(0.5)
            lat, arrivals = [], []

            def on_sample(smp):
                now = time.time_ns()
                att = smp.attachment.to_bytes()
                _, stamp = struct.unpack("<qq", att[:16])
                lat.append((now - stamp) / 1e3)
                arrivals.append(now)

            sub = session.declare_subscriber("0/joint_states/**", on_sample)
            while not arrivals and time.monotonic() < deadline:
                time.sleep(0.05)
            lat.clear()
            arrivals.clear()
            time.sleep(a.seconds)
            sub.undeclare()
            session.close()
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    if len(arrivals) < 2:
        sys.exit("no /joint_states received")
    span = (arrivals[-1] - arrivals[0]) / 1e9
    print(f"/joint_states over Zenoh on loopback, {a.seconds:.0f} s at --joint-states-rate "
          f"{a.rate:g}: {len(arrivals)} samples, {(len(arrivals) - 1) / span:.1f}/s; "
          f"put-to-receive latency p50 {pct(lat, 50):.0f} us p99 {pct(lat, 99):.0f} us "
          f"max {max(lat):.0f} us")


if __name__ == "__main__":
    main()

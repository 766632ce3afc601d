#!/usr/bin/env python3
"""A third-party ROS 2 client of `urcan … --zenoh`, without ROS: the Python `eclipse-zenoh`
package and rosbags' typestore (a CDR decoder and REP-2011 hasher of its own).

It connects to the bridge's endpoint, reads the ROS 2 graph from rmw_zenoh's liveliness tokens
(the node, its three publishers with their types, type hashes and QoS), checks each type hash
against the one rosbags computes from its own message definitions, then subscribes to
/joint_states, /<arm>/tcp_pose and /diagnostics on the key expressions the tokens name and
decodes every sample as ROS 2 would: the CDR payload, and the attachment (sequence number,
source timestamp, source GID) in the Zenoh serialization rmw_zenoh uses.

    tests/python/zenoh/ros2_check.py --connect tcp/127.0.0.1:PORT --arm NAME [--domain N] [--samples N]

tests/net_zenoh.rs (with the `zenoh` feature) passes --connect to the bridge it started; without
--connect it starts `urcan demo --serve --zenoh`
listening on a free port of 127.0.0.1 itself ($URCAN_BIN, else target/*/urcan), checks it and
stops it. Exits non-zero, printing every mismatch, on failure; prints one summary line on
success.
"""

import argparse
import math
import os
import pathlib
import socket
import subprocess
import struct
import sys
import tempfile
import time

import zenoh
from rosbags.typesys import Stores, get_typestore

UR_JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
             "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]


def fail(errors):
    for e in errors:
        print("FAIL:", e, file=sys.stderr)
    sys.exit(1)


def dds(ros_type):
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def serve_and_check(a):
    """Starts `urcan demo --serve --zenoh` on a free loopback port, checks it, stops it."""
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent / "lib"))
    from urcan_proc import urcan_bin  # noqa: E402
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    a.connect = f"tcp/127.0.0.1:{port}"
    with tempfile.TemporaryDirectory(prefix="urcan-zenoh-") as tmp:
        log = open(os.path.join(tmp, "demo.log"), "w+")
        proc = subprocess.Popen(
            [urcan_bin(), "demo", "--serve", "--socket", os.path.join(tmp, "urcan.sock"),
             "--duration", str(int(a.timeout) + 60), "--zenoh", "--zenoh-listen", a.connect,
             "--arm", a.arm, "--ros-domain", str(a.domain),
             # In the TCG guest the 4 ms preset: the guest's rate (docs/testing.md).
             *(["--config", "ur5-250hz"] if os.environ.get("URCAN_IN_GUEST") == "1" else [])],
            stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
        try:
            check(a)
        except SystemExit:
            log.seek(0)
            print("urcan demo --serve --zenoh said:\n" + log.read(), file=sys.stderr)
            raise
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", help="the bridge's endpoint; none: start one")
    ap.add_argument("--arm", default="urcan")
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--samples", type=int, default=50)
    ap.add_argument("--timeout", type=float, default=120.0)
    a = ap.parse_args()
    if a.connect:
        check(a)
    else:
        serve_and_check(a)


def check(a):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["{a.connect}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    # The bridge may still be starting: its endpoint is retried until the deadline.
    deadline = time.monotonic() + a.timeout
    while True:
        try:
            session = zenoh.open(conf)
            break
        except zenoh.ZError as e:
            if time.monotonic() > deadline:
                fail([f"cannot connect to {a.connect}: {e}"])
            time.sleep(0.5)
    ts = get_typestore(Stores.ROS2_JAZZY)
    errors = []

    topics = {
        "/joint_states": "sensor_msgs/msg/JointState",
        f"/{a.arm}/tcp_pose": "geometry_msgs/msg/PoseStamped",
        "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    }

    # The graph: every token of the domain. Retried until the bridge's are all there.
    while True:
        tokens = [str(r.ok.key_expr) for r in
                  session.liveliness().get(f"@ros2_lv/{a.domain}/**", timeout=5.0) if r.ok]
        parts = [t.split("/") for t in tokens]
        nodes = [p for p in parts if len(p) == 9 and p[5] == "NN" and p[8] == a.arm]
        pubs = {p[9].replace("%", "/"): p for p in parts if len(p) == 13 and p[5] == "MP"
                and p[8] == a.arm}
        if nodes and all(t in pubs for t in topics):
            break
        if time.monotonic() > deadline:
            fail([f"no node {a.arm} with publishers {sorted(topics)} in the tokens {tokens}"])
        time.sleep(0.2)

    node = nodes[0]
    if node[1] != str(a.domain) or node[6] != "%" or node[7] != "%":
        errors.append(f"node token {'/'.join(node)}: domain, enclave or namespace")
    keys = {}
    for topic, ros_type in topics.items():
        p = pubs[topic]
        if p[2] != node[2] or p[3] != node[4]:
            errors.append(f"{topic}: token of another session or node: {'/'.join(p)}")
        if p[10] != dds(ros_type):
            errors.append(f"{topic}: type {p[10]}, expected {dds(ros_type)}")
        want = ts.hash_rihs01(ros_type)
        if p[11] != want:
            errors.append(f"{topic}: type hash {p[11]}, rosbags computes {want}")
        if p[12] != ":2:,10:,:,:,,":
            errors.append(f"{topic}: QoS {p[12]}, expected reliable volatile keep-last 10")
        keys[topic] = f"{a.domain}/{topic.strip('/')}/{p[10]}/{p[11]}"

    got = {t: [] for t in topics}

    def listener(topic):
        def on_sample(s):
            att = s.attachment.to_bytes() if s.attachment is not None else None
            got[topic].append((s.payload.to_bytes(), att))
        return on_sample

    subs = [session.declare_subscriber(keys[t], listener(t)) for t in topics]
    while len(got["/joint_states"]) < a.samples or not got["/diagnostics"]:
        if time.monotonic() > deadline:
            fail(errors + [f"received {[(t, len(v)) for t, v in got.items()]} before the timeout"])
        time.sleep(0.05)
    for s in subs:
        s.undeclare()

    for topic, ros_type in topics.items():
        seqs, gids = [], set()
        for payload, att in got[topic]:
            if payload[:4] != b"\x00\x01\x00\x00":
                errors.append(f"{topic}: encapsulation {payload[:4].hex()}, expected CDR LE")
                break
            try:
                msg = ts.deserialize_cdr(payload, ros_type)
            except Exception as e:  # noqa: BLE001 - any decoding error is the finding
                errors.append(f"{topic}: rosbags cannot decode a sample: {e}")
                break
            if att is None or len(att) != 33 or att[16] != 16:
                errors.append(f"{topic}: attachment {att!r}: expected 33 bytes (i64, i64, 16-byte GID)")
                break
            seq, stamp = struct.unpack("<qq", att[:16])
            seqs.append(seq)
            gids.add(att[17:])
            if abs(stamp / 1e9 - time.time()) > 3600:
                errors.append(f"{topic}: source timestamp {stamp} is not the wall clock")
                break
            if topic == "/joint_states":
                if list(msg.name) != UR_JOINTS:
                    errors.append(f"/joint_states names {list(msg.name)}")
                    break
                if len(msg.position) != 6 or len(msg.velocity) != 6 or len(msg.effort) != 6 \
                        or not all(math.isfinite(x) for x in msg.position):
                    errors.append(f"/joint_states values {msg.position} {msg.velocity} {msg.effort}")
                    break
                if msg.header.stamp.sec < 1_577_836_800:
                    errors.append(f"/joint_states stamp {msg.header.stamp} is not a date")
                    break
            if topic.endswith("/tcp_pose") and msg.header.frame_id != "base":
                errors.append(f"{topic}: frame {msg.header.frame_id!r}, expected base")
                break
            if topic == "/diagnostics" and not msg.status:
                errors.append("/diagnostics: no status")
                break
        if len(gids) > 1:
            errors.append(f"{topic}: {len(gids)} different GIDs from one publisher")
        if any(b <= a_ for a_, b in zip(seqs, seqs[1:])):
            errors.append(f"{topic}: sequence numbers not increasing: {seqs[:10]}…")

    session.close()
    if errors:
        fail(errors)
    print(f"ok: {a.connect}: node /{a.arm} and {len(topics)} publishers in the graph, "
          f"{len(got['/joint_states'])} /joint_states, {len(got[f'/{a.arm}/tcp_pose'])} tcp_pose, "
          f"{len(got['/diagnostics'])} /diagnostics decoded")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Reads an `urcan sim --record` file with the Python `mcap` reader and `mcap-ros2-support`'s
decoder (what Foxglove and rosbag2 users' tools run) and decodes every message with the
ros2msg schemas the file carries: none may fail, each topic has its type, the joint states
name the config's joints, the TCP pose is in frame `base`, the CAN frames are the candump log
of the same run and the diagnostics report the master and six drives.

Needs no CAN interface. With a file argument it checks that file (tests/record_mcap.rs passes
one, with the candump log as a second argument); without one it records a short sim with
$URCAN_BIN (or target/*/urcan) itself. Exits non-zero, printing every mismatch, on failure.
"""

import pathlib
import subprocess
import sys
import tempfile

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent / "lib"))

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

TYPES = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/urcan/tcp_pose": "geometry_msgs/msg/PoseStamped",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/urcan/can": "can_msgs/msg/Frame",
}
UR_JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
             "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]


def record(tmp: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    from urcan_proc import urcan_bin
    mcap_path, log = tmp / "sim.mcap", tmp / "sim.log"
    subprocess.run([urcan_bin(), "sim", "--plant", "fast", "--trajectory", "hold",
                    "--duration", "1", "--record", str(mcap_path), "--log", str(log)],
                   check=True, stdout=subprocess.DEVNULL)
    return mcap_path, log


def check(mcap_path: pathlib.Path, log: pathlib.Path | None) -> list[str]:
    problems = []
    counts = {t: 0 for t in TYPES}
    frames = []
    diags = []
    with open(mcap_path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if summary is None:
            problems.append("no summary: the file was not finished")
        header = reader.get_header()
        if header.profile != "ros2":
            problems.append(f"profile {header.profile!r}")
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            want = TYPES.get(channel.topic)
            if want is None or schema.name != want or schema.encoding != "ros2msg" \
                    or channel.message_encoding != "cdr":
                problems.append(f"{channel.topic}: {schema.name} {schema.encoding} "
                                f"{channel.message_encoding}")
                continue
            counts[channel.topic] += 1
            stamp = decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec
            if stamp != message.log_time:
                problems.append(f"{channel.topic} #{message.sequence}: stamp {stamp} != log time "
                                f"{message.log_time}")
            if channel.topic == "/joint_states":
                if list(decoded.name) != UR_JOINTS or len(decoded.position) != 6 \
                        or len(decoded.velocity) != 6 or len(decoded.effort) != 6:
                    problems.append(f"joint state {decoded}")
            elif channel.topic == "/urcan/tcp_pose":
                q = decoded.pose.orientation
                if decoded.header.frame_id != "base" or abs(q.x**2 + q.y**2 + q.z**2 + q.w**2 - 1) > 1e-9:
                    problems.append(f"pose {decoded}")
            elif channel.topic == "/urcan/can":
                frames.append((message.log_time // 1000, decoded.id, bytes(decoded.data[:decoded.dlc])))
            else:
                diags.append(decoded)
        if summary is not None:
            stats = summary.statistics
            if stats.message_count != sum(counts.values()):
                problems.append(f"statistics say {stats.message_count} messages, read {sum(counts.values())}")
    if counts["/joint_states"] == 0 or counts["/joint_states"] != counts["/urcan/tcp_pose"]:
        problems.append(f"counts {counts}")
    for d in diags:
        names = [s.name for s in d.status]
        if len(names) != 7 or names[0] != "urcan: master" or "node 6" not in names[6]:
            problems.append(f"diagnostics {names}")
    if not diags:
        problems.append("no diagnostics")
    if log is not None:
        want = []
        for line in log.read_text().splitlines():
            # candump -L: (SECONDS.MICROS) IFACE ID#DATA
            ts, _iface, body = line.split()
            secs, micros = ts.strip("()").split(".")
            cob, data = body.split("#")
            want.append((int(secs) * 10**6 + int(micros), int(cob, 16), bytes.fromhex(data)))
        if want != frames:
            problems.append(f"CAN channel: {len(frames)} frames, candump log {len(want)}; first "
                            f"difference at {next((i for i, (a, b) in enumerate(zip(frames, want)) if a != b), min(len(frames), len(want)))}")
    print(f"mcap_check: {mcap_path.name}: " + ", ".join(f"{t} {n}" for t, n in counts.items()))
    return problems


def main() -> int:
    if len(sys.argv) > 1:
        problems = check(pathlib.Path(sys.argv[1]),
                         pathlib.Path(sys.argv[2]) if len(sys.argv) > 2 else None)
    else:
        with tempfile.TemporaryDirectory() as d:
            problems = check(*record(pathlib.Path(d)))
    for p in problems:
        print(f"mcap_check: {p}", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())

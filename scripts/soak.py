#!/usr/bin/env python3
"""The inside half of scripts/soak.sh: runs where vcan exists (the host, or the qemu guest).

Starts `urcan emulate` (1 % of every drive's transmitted frames dropped) and `urcan run` on
$URCAN_VCAN, then for SECONDS drives a jog pattern over the control socket (Cartesian jogs
along ±x, ±z and joint jogs of every joint, renewed every 50 ms, 2 s each, with rests) while a
telemetry subscription at 50 Hz records the largest |q_ref - q| of every joint, and the
bridge's RSS and CPU time are sampled every 5 s from /proc. At the end it stops the bridge
and prints one JSON report and a summary: missed cycles (SYNCs without every TPDO1), TPDOs
missing, faults, max tracking error, RSS after the warm-up and at the end, bridge CPU (% of
one core and µs per cycle).

Usage: soak.py SECONDS CONFIG URCAN_BIN
Env: URCAN_SOAK_PACE=wall (default: the drives and the bridge on the wall clock, the real-time
figures are the machine's) or bus (`urcan run --pace bus`, `urcan emulate --clock sync`: a slow or
loaded machine holds cycles instead of missing them; what CI runs, where only faults, RSS growth
and tracking are judged).
"""
import json
import os
import socket
import subprocess
import sys
import tempfile
import time

# RSS growth is measured from the first sample after this much of the soak (60 s, or half of a
# shorter soak such as CI's 60 s one).
WARMUP_S = 60.0


def proc_stat(pid):
    """(rss_kib, cpu_seconds) of a process."""
    rss = 0
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                rss = int(line.split()[1])
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    tick = os.sysconf("SC_CLK_TCK")
    return rss, (int(fields[11]) + int(fields[12])) / tick


class Socket:
    def __init__(self, path, timeout=30.0):
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                self.s.connect(path)
                break
            except OSError:
                self.s.close()
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        self.s.setblocking(False)
        self.buf = b""
        self.next_id = 1

    def send(self, cmd, **fields):
        msg = {"id": self.next_id, "cmd": cmd, **fields}
        self.next_id += 1
        self.s.setblocking(True)
        self.s.sendall((json.dumps(msg) + "\n").encode())
        self.s.setblocking(False)

    def lines(self):
        try:
            while True:
                chunk = self.s.recv(1 << 16)
                if not chunk:
                    raise EOFError("the bridge closed the control socket")
                self.buf += chunk
        except BlockingIOError:
            pass
        *done, self.buf = self.buf.split(b"\n")
        return [json.loads(x) for x in done if x.strip()]


def pattern():
    """The jog pattern, forever: (request, fields, seconds); None = rest."""
    v = 0.05
    while True:
        for lin in ([v, 0, 0], [-v, 0, 0], [0, 0, v], [0, 0, -v]):
            yield "jog", {"linear": lin, "angular": [0, 0, 0], "frame": "base"}, 2.0
            yield None, {}, 0.5
        for j in range(1, 7):
            for s in (0.2, -0.2):
                yield "jog_joint", {"joint": j, "speed": s}, 1.0
                yield None, {}, 0.3


def main():
    seconds, config, urcan = float(sys.argv[1]), sys.argv[2], sys.argv[3]
    warmup_s = min(WARMUP_S, seconds / 2)
    pace = os.environ.get("URCAN_SOAK_PACE", "wall")
    if pace not in ("wall", "bus"):
        sys.exit(f"soak: URCAN_SOAK_PACE must be wall or bus, not {pace!r}")
    emu_clock = ["--clock", "sync"] if pace == "bus" else []
    run_pace = ["--pace", "bus"] if pace == "bus" else []
    iface = os.environ.get("URCAN_VCAN", "vcan0")
    plant = ["--plant", "fast"]
    tmp = tempfile.mkdtemp(prefix="urcan-soak-")
    sock = os.path.join(tmp, "urcan.sock")
    drops = []
    for n in range(1, 7):
        drops += ["--drop", f"{n}:0.01"]
    emu_log = open(os.path.join(tmp, "emulate.log"), "w")
    emu = subprocess.Popen([urcan, "emulate", "--iface", iface, "--config", config, *plant, *emu_clock,
                            *drops],
                           stdin=subprocess.DEVNULL, stdout=emu_log, stderr=subprocess.STDOUT)
    time.sleep(2.0)
    run_log = open(os.path.join(tmp, "run.log"), "w")
    bridge = subprocess.Popen([urcan, "run", "--iface", iface, "--config", config, "--controller",
                               "pd", "--socket", sock, *run_pace, "--json"],
                              stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=run_log)
    report = {"seconds": seconds, "config": config, "iface": iface, "drop_fraction": 0.01,
              "pace": pace}
    try:
        c = Socket(sock)
        c.send("subscribe", rate_hz=50)
        # Wait for Running.
        deadline = time.monotonic() + 60
        phase = None
        while phase != "running":
            for m in c.lines():
                t = m.get("telemetry")
                if t:
                    phase = t.get("phase")
            if time.monotonic() > deadline or bridge.poll() is not None:
                raise RuntimeError(f"the bridge did not reach Running (phase {phase})")
            time.sleep(0.02)
        t0 = time.monotonic()
        max_err = [0.0] * 6
        samples = []
        events = []
        faults = []
        refused = 0
        refusals = []
        jog = pattern()
        req, fields, dur = next(jog)
        step_end = t0 + dur
        last_renew = 0.0
        next_sample = t0
        while True:
            now = time.monotonic()
            if now >= next_sample:
                rss, cpu = proc_stat(bridge.pid)
                samples.append((now - t0, rss, cpu))
                next_sample += 5.0
            if now - t0 >= seconds:
                break
            if now >= step_end:
                if req is not None:
                    c.send("jog_stop")
                req, fields, dur = next(jog)
                step_end = now + dur
                last_renew = 0.0
            if req is not None and now - last_renew >= 0.05:
                c.send(req, **fields)
                last_renew = now
            for m in c.lines():
                t = m.get("telemetry")
                if t:
                    if t.get("fault"):
                        faults.append(t.get("fault_text") or str(t["fault"]))
                    if t.get("phase") != "running":
                        # The reference after a fault or a stop is not a tracking target.
                        continue
                    for j, jt in enumerate(t.get("joints", [])[:6]):
                        if jt.get("q") is not None and jt.get("q_ref") is not None:
                            max_err[j] = max(max_err[j], abs(jt["q_ref"] - jt["q"]))
                elif "event" in m:
                    if m.get("text") and ("FAULT" in m["text"] or "bus:" in m["text"]):
                        events.append(m["text"])
                elif m.get("ok") is False:
                    refused += 1
                    if len(refusals) < 5:
                        refusals.append((m.get("error") or {}).get("message"))
            if bridge.poll() is not None:
                raise RuntimeError("the bridge exited during the soak")
            time.sleep(0.01)
        c.send("jog_stop")
        rss_end, cpu_end = proc_stat(bridge.pid)
        c.send("stop")
        out, _ = bridge.communicate(timeout=60)
        run = json.loads(out.decode().strip().splitlines()[-1]) if out.strip() else {}
        warm = [s for s in samples if s[0] >= warmup_s] or samples
        wall = samples[-1][0] - samples[0][0] if len(samples) > 1 else 0.0
        cpu_s = samples[-1][2] - samples[0][2] if len(samples) > 1 else 0.0
        cycles = run.get("cycles", 0)
        report.update({
            "cycles": cycles,
            "missed_cycles": cycles - run.get("complete_cycles", 0),
            "tpdo_missing": run.get("tpdo_missing"),
            "tpdo_late": run.get("tpdo_late"),
            "bus_conditions": run.get("bus_conditions"),
            "tx_dropped": run.get("tx_dropped"),
            "held_cycles": run.get("held_cycles"),
            "kernel_drops": run.get("kernel_drops"),
            "phase": run.get("phase"),
            "fault": run.get("fault") or (faults[0] if faults else None),
            "max_tracking_error_rad": max_err,
            "rss_kib_after_warmup": warm[0][1],
            "rss_kib_end": rss_end,
            "rss_growth_kib": rss_end - warm[0][1],
            "bridge_cpu_percent": 100.0 * cpu_s / wall if wall > 0 else None,
            "bridge_cpu_us_per_cycle": 1e6 * (cpu_end - samples[0][2]) / cycles if cycles else None,
            "sync_jitter_us": run.get("sync_jitter_us"),
            "compute_us": run.get("compute_us"),
            "refused_requests": refused,
            "first_refusals": refusals,
            "events": events[:50],
        })
    finally:
        for p in (bridge, emu):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
    print(json.dumps(report))
    print(f"soak: {report.get('cycles')} cycles, {report.get('missed_cycles')} missed, "
          f"{report.get('tpdo_missing')} TPDOs missing, fault {report.get('fault')}, "
          f"max tracking error {max(report.get('max_tracking_error_rad', [0])):.3e} rad, "
          f"RSS {report.get('rss_kib_after_warmup')} -> {report.get('rss_kib_end')} KiB, "
          f"bridge CPU {report.get('bridge_cpu_percent') or 0:.1f} % "
          f"({report.get('bridge_cpu_us_per_cycle') or 0:.1f} us/cycle)", file=sys.stderr)
    ok = report.get("fault") is None and report.get("phase") in ("stopped", "Stopped")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()

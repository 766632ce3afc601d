#!/usr/bin/env python3
"""Every case of docs/controllers.md run under supervision, and each supervision fault checked
against the same run with the supervisor observing only (`urcan sim --observe-supervision`).

The configurations are the report's: config/ur5.toml and config/ur5-250hz.toml (every
controller), and the re-tuned stiffness configurations of docs/controllers-data/ (each for the
two controllers whose gains it holds). The cases are scripts/controller-report.sh's: circle,
sine, circle-b, sine-b, circle-b and sine-b with a 2 kg payload, the 20 N*m 10 ms impulse during
a hold, and circle-stop.

For a fault the observed run says whether it was a true one: how far the arm went from its
path (max tracking error), how often the bridge and the drives clamped torque, how often a
torque sensor read the end of its range, and the torque ripple after the stop. Prints one line
per fault and the count; exit status 0 (the verdict is the reader's, from those figures).

URCAN_BIN: the binary (default target/release/urcan). URCAN_SWEEP_CONFIGS: a space-separated
subset of the configuration labels to run (e.g. "250Hz").
"""
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = os.environ.get("URCAN_BIN", str(ROOT / "target/release/urcan"))
ALL = ["pd", "pd-motor", "sp", "sp-central", "pd-drive", "sp-drive"]
CASES = [
    ("circle", ["--trajectory", "circle"]),
    ("sine", ["--trajectory", "sine"]),
    ("circle-b", ["--trajectory", "circle-b"]),
    ("sine-b", ["--trajectory", "sine-b"]),
    ("circle-b+2kg", ["--trajectory", "circle-b", "--payload", "2"]),
    ("sine-b+2kg", ["--trajectory", "sine-b", "--payload", "2"]),
    ("impulse", ["--trajectory", "hold", "--impulse", "0,20,0"]),
    ("circle-stop", ["--trajectory", "circle-stop"]),
]


def configs():
    out = [("K=5e4", ROOT / "config/ur5.toml", ALL), ("250Hz", ROOT / "config/ur5-250hz.toml", ALL)]
    data = ROOT / "docs/controllers-data"
    for f in sorted(data.glob("K_*.toml")):
        k, rest = f.stem[2:].split("-", 1)
        # The file names the two controllers whose gains it holds, joined by "-".
        pair = [(a, b) for a in ALL for b in ALL if a != b and f"{a}-{b}" == rest]
        if len(pair) != 1:
            sys.exit(f"{f}: cannot tell which controllers it holds")
        out.append((f"K={k}", f, list(pair[0])))
    pick = os.environ.get("URCAN_SWEEP_CONFIGS")
    if pick:
        out = [c for c in out if c[0] in pick.split()]
    return out


def sim(cfg, c, args, observe=False):
    cmd = [BIN, "sim", "--config", str(cfg), "--controller", c, "--json", *args]
    if observe:
        cmd.append("--observe-supervision")
    env = dict(os.environ, URCAN_LOG="error", URCAN_PROGRESS="off")
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if not p.stdout.strip():
        return {"fault": "run failed: " + p.stderr.strip()[-300:]}
    return json.loads(p.stdout)


def evidence(r):
    """What the observed run did, in the figures that tell an unstable arm from a false trip."""
    seen = next((e for e in r.get("events", []) if "supervision observed" in e), "no trip")
    return (
        f"max error {1e3 * r['max_tracking_error_rad']:.1f} mrad, RMS "
        f"{1e3 * r['rms_tracking_error_rad']:.2f} mrad, bridge clamped "
        f"{r['saturated_cycles']}/{r['cycles']} cycles, drives clamped "
        f"{r['drive_saturated_ticks']}/{r['drive_ticks']} ticks, sensor at its range end "
        f"{r.get('torque_sensor_saturated_cycles', '?')} cycles, ripple "
        f"{r['residual_torque_ripple_nm']:.1f} N*m, peak current {r['peak_current_a']:.1f} A; "
        f"observed: {seen}"
    )


def main():
    runs = faults = 0
    for label, cfg, ctls in configs():
        for c in ctls:
            for case, args in CASES:
                runs += 1
                r = sim(cfg, c, args)
                if not r.get("fault"):
                    continue
                faults += 1
                o = sim(cfg, c, args, observe=True)
                why = evidence(o) if o.get("max_tracking_error_rad") is not None else o.get("fault")
                print(f"{label} {c} {case}: FAULT {r['fault']}\n    unsupervised: {why}", flush=True)
            print(f"# {label} {c}: done ({runs} runs, {faults} faults so far)", file=sys.stderr, flush=True)
    print(f"{faults} supervision faults in {runs} runs")


if __name__ == "__main__":
    main()

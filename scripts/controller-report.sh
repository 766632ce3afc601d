#!/usr/bin/env bash
# The controller comparison of docs/controllers.md: every controller (pd, pd-motor, sp,
# sp-central, pd-drive, sp-drive), each at its own gains from `urcan tune` (the same search,
# the same budget, tuned on the training paths circle and sine), reported on the held-out
# paths circle-b and sine-b, with a 2 kg payload the controller does not know (on the held-out
# paths), and for a 20 N*m, 10 ms torque pulse about the base y axis at the flange during a
# hold, and the vibration left after a fast stop (circle-stop: 0.2 s ramps). Plant: stick-slip
# friction, datasheet-like sensor noise (the defaults of `urcan sim`).
#
# Stiffness K = 1e4 / 2.5e4 / 5e4 / 1e5 N*m/rad for joints 1-3 (every joint's K scaled by the
# same factor; 5e4 is the shipped config/ur5.toml, tuned by `urcan tune --write`), at 500 Hz,
# and the shipped stiffness at 250 Hz (config/ur5-250hz.toml). Every configuration but the two
# shipped ones is re-tuned here. Writes docs/controllers.md.
#
# URCAN_REPORT_KS: the stiffnesses to run (default "1e4 2.5e4 5e4 1e5"); URCAN_REPORT_250=0
# skips 250 Hz; URCAN_REPORT_JOBS (default 2) configurations at a time; URCAN_BIN: a binary
# to use instead of building the release one; URCAN_REPORT_KEEP: copy the raw JSON lines there;
# URCAN_REPORT_MERGE: JSON-lines files of an earlier run to add (a report built in parts);
# URCAN_REPORT_LOGS: a directory to copy each `urcan tune` log and each re-tuned config into.
# URCAN_REPORT_CTLS: the controllers to run (default all six; a report built in parts);
# URCAN_REPORT_DIAG=0 skips the diagnosis of sp-drive at the shipped stiffness (variants of its
# shipped gains, one factor at a time, and both drive loops with ideal sensors).
# Progress: one line per finished step on stderr.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
if [ -n "${URCAN_BIN:-}" ]; then
    URCAN=$URCAN_BIN
else
    cargo build --release --bin urcan
    URCAN=target/release/urcan
fi
work=$(mktemp -d "${TMPDIR:-/tmp}/urcan-report.XXXXXX")
trap 'rm -rf "$work"' EXIT
read -r -a ctls <<<"${URCAN_REPORT_CTLS:-pd pd-motor sp sp-central pd-drive sp-drive}"
read -r -a ks <<<"${URCAN_REPORT_KS:-1e4 2.5e4 5e4 1e5}"
start=$SECONDS
note() { printf 'controller report: %s (%d s)\n' "$*" $((SECONDS - start)) >&2; }

sim() { # CFG CONTROLLER ARGS... -> one JSON line (or a fault record)
    local cfg=$1 c=$2
    shift 2
    local r
    r=$(URCAN_LOG=error URCAN_PROGRESS=off "$URCAN" sim --config "$cfg" --controller "$c" --json "$@" 2>"$work/err.$$" || true)
    [ -n "$r" ] || r=$(python3 -c 'import json, sys; print(json.dumps({"fault": open(sys.argv[1]).read().strip()[-200:] or "run failed"}))' "$work/err.$$")
    echo "$r"
}

# One configuration: NAME CFG RETUNE(0/1); JSON lines on stdout.
one() {
    local name=$1 cfg=$2 retune=$3
    for c in "${ctls[@]}"; do
        if [ "$retune" = 1 ]; then
            if ! URCAN_LOG=error URCAN_PROGRESS=off "$URCAN" tune --config "$cfg" --controller "$c" --write "$cfg" >"$work/tune-$name-$c.log" 2>&1; then
                echo "{\"cfg\":\"$name\",\"c\":\"$c\",\"case\":\"tune\",\"r\":{\"fault\":$(python3 -c 'import json,sys; print(json.dumps(open(sys.argv[1]).read().strip().splitlines()[-1][-200:]))' "$work/tune-$name-$c.log")}}"
                note "$name: no gains for $c"
                continue
            fi
            # What `urcan tune` printed (evaluations, winner, where it sits along every coordinate).
            echo "{\"cfg\":\"$name\",\"c\":\"$c\",\"case\":\"tune-log\",\"r\":{\"log\":$(python3 -c 'import json,sys; print(json.dumps(open(sys.argv[1]).read()))' "$work/tune-$name-$c.log")}}"
            if [ -n "${URCAN_REPORT_LOGS:-}" ]; then
                mkdir -p "$URCAN_REPORT_LOGS"
                cp "$work/tune-$name-$c.log" "$URCAN_REPORT_LOGS/tune-${name//[^A-Za-z0-9.+-]/_}-$c.log"
                cp "$cfg" "$URCAN_REPORT_LOGS/${name//[^A-Za-z0-9.+-]/_}.toml"
            fi
            note "$name: tuned $c"
        fi
        for p in circle sine circle-b sine-b; do
            echo "{\"cfg\":\"$name\",\"c\":\"$c\",\"case\":\"$p\",\"r\":$(sim "$cfg" "$c" --trajectory "$p")}"
        done
        for p in circle-b sine-b; do
            echo "{\"cfg\":\"$name\",\"c\":\"$c\",\"case\":\"$p+2kg\",\"r\":$(sim "$cfg" "$c" --trajectory "$p" --payload 2)}"
        done
        echo "{\"cfg\":\"$name\",\"c\":\"$c\",\"case\":\"impulse\",\"r\":$(sim "$cfg" "$c" --trajectory hold --impulse 0,20,0)}"
        echo "{\"cfg\":\"$name\",\"c\":\"$c\",\"case\":\"circle-stop\",\"r\":$(sim "$cfg" "$c" --trajectory circle-stop)}"
        note "$name: measured $c"
    done
}

scaled() { # K -> config path
    local K=$1 out="$work/k$1.toml"
    python3 - "$K" config/ur5.toml "$out" <<'PY'
import re, sys
k, src, dst = float(sys.argv[1]), sys.argv[2], sys.argv[3]
f = k / 5e4
text = open(src).read()
text = re.sub(r"^stiffness = ([0-9.e+-]+)$", lambda m: "stiffness = %r" % (float(m.group(1)) * f), text, flags=re.M)
open(dst, "w").write(text)
PY
    echo "$out"
}

# Why sp-drive does not beat pd-drive at the shipped stiffness: the shipped sp-drive gains and
# variants of them (one factor changed at a time) on the held-out paths, and pd-drive and
# sp-drive with ideal sensors. JSON lines with case "diag:<label>:<path>" (config/ur5.toml).
variant() { # LABEL OMEGA_FACTOR K_TAU|- D_TAU_FACTOR [MARGIN] -> config path
    local out="$work/diag-$1.toml"
    python3 - "$2" "$3" "$4" "${5:-1}" config/ur5.toml "$out" <<'PY'
import json, re, sys
f, kt, fd, mg = float(sys.argv[1]), sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
src, dst = sys.argv[5], sys.argv[6]
text = open(src).read()
m = re.search(r"^\[control\.sp_drive\]\n(.*?)(?=^\[|\Z)", text, flags=re.M | re.S)
v = {}
for line in m.group(1).splitlines():
    if "=" in line:
        k, x = (s.strip() for s in line.split("=", 1))
        v[k] = json.loads(x) if x.startswith("[") else x
kt0 = v["k_tau"][0]
kt = kt0 if kt == "-" else float(kt)
# The tuner's rules (src/harness/tune.rs): kp ~ omega^2, kd ~ omega, ki ~ omega^3, and
# D_tau = factor * 2 * 0.7 * omega_tau * B / K with omega_tau^2 = K (1 + K_tau) / B, so at a
# fixed factor D_tau ~ sqrt(1 + K_tau).
v["kp"] = [x * f * f for x in v["kp"]]
v["kd"] = [x * f for x in v["kd"]]
v["ki"] = [x * f ** 3 for x in v["ki"]]
v["k_tau"] = [kt] * 6
v["d_tau"] = [x * fd * ((1 + kt) / (1 + kt0)) ** 0.5 for x in v["d_tau"]]
# MARGIN: then every loop's bandwidth raised as the tuner's margin run does
# (ControlConfig::bandwidth_scaled: kp, K_tau x m^2; kd, D_tau x m; ki x m^3).
for k, e in (("kp", 2), ("kd", 1), ("ki", 3), ("k_tau", 2), ("d_tau", 1)):
    v[k] = [x * mg ** e for x in v[k]]
body = "".join(f"{k} = {json.dumps(x) if isinstance(x, list) else x}\n" for k, x in v.items()) + "\n"
open(dst, "w").write(text[: m.start(1)] + body + text[m.end(1):])
PY
    echo "$out"
}
diag() {
    emit() { # LABEL CFG CONTROLLER SIM-ARGS...
        local label=$1 cfg=$2 c=$3 p
        shift 3
        for p in circle-b sine-b; do
            echo "{\"cfg\":\"K=5e4\",\"c\":\"$c\",\"case\":\"diag:$label:$p\",\"r\":$(sim "$cfg" "$c" --trajectory "$p" "$@")}"
        done
    }
    emit "noise off" config/ur5.toml pd-drive --noise off
    emit "noise off" config/ur5.toml sp-drive --noise off
    emit "margin run (every loop x1.2)" "$(variant m12 1 - 1 1.2)" sp-drive
    emit "omega x1.2" "$(variant w12 1.2 - 1)" sp-drive
    emit "omega x1.44" "$(variant w144 1.44 - 1)" sp-drive
    for kt in 1 2 3; do
        emit "k_tau $kt" "$(variant kt$kt 1 $kt 1)" sp-drive
    done
    emit "k_tau 3, noise off" "$(variant kt3 1 3 1)" sp-drive --noise off
    emit "k_tau 3, d_tau x2" "$(variant kt3d2 1 3 2)" sp-drive
    emit "k_tau 3, d_tau x2, noise off" "$(variant kt3d2 1 3 2)" sp-drive --noise off
    emit "k_tau 3, d_tau x2, omega x1.2" "$(variant kt3d2w12 1.2 3 2)" sp-drive
    emit "k_tau 3, d_tau x2, margin run" "$(variant kt3d2m12 1 3 2 1.2)" sp-drive
    emit "k_tau 6, d_tau x2" "$(variant kt6d2 1 6 2)" sp-drive
    note "diagnosis of sp-drive at K=5e4"
}

jobs_max=${URCAN_REPORT_JOBS:-2}
pids=()
run_bg() {
    while [ "$(jobs -rp | wc -l)" -ge "$jobs_max" ]; do wait -n; done
    "$@" &
    pids+=($!)
}
for K in "${ks[@]}"; do
    cfg=$(scaled "$K")
    retune=1
    [ "$K" = 5e4 ] && retune=0
    run_bg one "K=$K" "$cfg" "$retune" >"$work/k$K.jsonl"
done
if [ "${URCAN_REPORT_250:-1}" = 1 ]; then
    cp config/ur5-250hz.toml "$work/250.toml"
    run_bg one "250 Hz" "$work/250.toml" 0 >"$work/k250.jsonl"
fi
if [ "${URCAN_REPORT_DIAG:-1}" = 1 ]; then
    run_bg diag >"$work/kdiag.jsonl"
fi
wait "${pids[@]}"
cat "$work"/k*.jsonl ${URCAN_REPORT_MERGE:-} >"$work/results.jsonl"
[ -z "${URCAN_REPORT_KEEP:-}" ] || cp "$work/results.jsonl" "$URCAN_REPORT_KEEP"
# The torque loop alone on the drive bench (harness::torque_rig): its stable Kτ range as each
# factor of the loop changes alone. About 30 s of CPU in a release build.
"$URCAN" torque-loop >"$work/torque-loop.md"
note "torque-loop bench"
python3 scripts/controller-report.py "$work/results.jsonl" "$work/torque-loop.md" >docs/controllers.md
note "wrote docs/controllers.md"

#!/usr/bin/env bash
# The shipped `sp-drive` gains of config/ur5.toml with stronger torque feedback (Kτ = 3 and 8,
# Dτ by the tuner's rule at the shipped factor, i.e. Dτ ∝ √(1+Kτ)) under each τ̇ source and
# loop rate of the drive's torque loop ([control.torque_loop], written to 0x2010:4–6), on the
# held-out paths: whether what the bench (`urcan torque-loop`) finds holds in the whole arm.
# Prints a Markdown table (docs/controllers.md). About 30 runs of `urcan sim`, ~1 s each.
# URCAN_BIN: a binary to use instead of building the release one.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
if [ -n "${URCAN_BIN:-}" ]; then
    URCAN=$URCAN_BIN
else
    cargo build --release --bin urcan >&2
    URCAN=target/release/urcan
fi
work=$(mktemp -d "${TMPDIR:-/tmp}/urcan-remedies.XXXXXX")
trap 'rm -rf "$work"' EXIT
variant() { # OUT RATE SOURCE K_TAU|-
    python3 - config/ur5.toml "$@" <<'PY'
import json, re, sys
src, dst, rate, source, kt = sys.argv[1:6]
text = open(src).read()
m = re.search(r"^\[control\.sp_drive\]\n(.*?)(?=^\[|\Z)", text, flags=re.M | re.S)
body = m.group(1)
def arr(key):
    return json.loads(re.search(r"^%s = (\[.*\])$" % key, body, flags=re.M).group(1))
def put(key, v):
    global body
    mm = re.search(r"^%s = (\[.*\])$" % key, body, flags=re.M)
    body = body[: mm.start(1)] + json.dumps(v) + body[mm.end(1):]
if kt != "-":
    kt0 = arr("k_tau")
    put("d_tau", [d * ((1 + float(kt)) / (1 + k0)) ** 0.5 for d, k0 in zip(arr("d_tau"), kt0)])
    put("k_tau", [float(kt)] * 6)
text = text[: m.start(1)] + body + text[m.end(1):]
text += '\n[control.torque_loop]\nrate_hz = %s\ntau_dot = "%s"\ntau_dot_hz = 500.0\n' % (rate, source)
open(dst, "w").write(text)
PY
}
echo "| 0x2010 loop | Kτ | circle-b / sine-b (mrad) | mean | drive-clamped ticks | fault |"
echo "|---|---|---|---|---|---|"
for loop in "4000 filtered-difference" "4000 observer" "4000 observer-predicted" "4000 motor-side" "20000 filtered-difference"; do
    read -r rate source <<<"$loop"
    for kt in - 3 8; do
        cfg="$work/v.toml"
        variant "$cfg" "$rate" "$source" "$kt"
        for p in circle-b sine-b; do
            URCAN_LOG=error URCAN_PROGRESS=off "$URCAN" sim --config "$cfg" --controller sp-drive --trajectory "$p" --json 2>/dev/null || true
            echo
        done | python3 -c '
import json, sys
rate, source, kt = sys.argv[1:4]
rs = [json.loads(l) for l in sys.stdin if l.strip()]
rms = [r["rms_tracking_error_rad"] * 1e3 for r in rs]
clamp = " / ".join("%d" % r["drive_saturated_ticks"] for r in rs)
fault = "; ".join(sorted({(r.get("fault") or "")[:60] for r in rs} - {""})) or "—"
kt = "shipped (0.184)" if kt == "-" else kt
print("| %s Hz, %s | %s | %s | %.4f | %s | %s |" % (rate, source, kt, " / ".join("%.4f" % x for x in rms), sum(rms) / len(rms), clamp, fault))
' "$rate" "$source" "$kt"
    done
done

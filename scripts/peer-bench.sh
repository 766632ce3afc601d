#!/usr/bin/env bash
# urcan's model math against the reference implementations, measured side by side: the shared
# peer benchmarks (ur_kinematics' inverse/forward, Pinocchio's rnea/crba; built from their
# published packages by shared/peer-bench/run.sh) and `urcan bench --json`, one after the
# other in each round so that both see the same machine load. Prints the medians over the
# rounds and the ratios urcan/peer with their goals, and the machine (date, nproc, CPU, load).
#
# Usage: scripts/peer-bench.sh [ROUNDS]     (default 3; PEER_BENCH_SH overrides the peer script,
#                                           URCAN_BIN a prebuilt urcan binary)
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
ROUNDS=${1:-3}
PEER=${PEER_BENCH_SH:-}
if [ -z "$PEER" ]; then
  for c in "$ROOT/../shared/peer-bench/run.sh" "$ROOT/shared/peer-bench/run.sh" /work/shared/peer-bench/run.sh; do
    if [ -x "$c" ] || [ -f "$c" ]; then PEER=$c; break; fi
  done
fi
[ -n "$PEER" ] || { echo "peer-bench: shared/peer-bench/run.sh not found (set PEER_BENCH_SH)" >&2; exit 1; }
BIN=${URCAN_BIN:-}
if [ -z "$BIN" ]; then
  (cd "$ROOT" && cargo build --release -q --bin urcan)
  BIN=$ROOT/target/release/urcan
fi
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)" >&2
for r in $(seq 1 "$ROUNDS"); do
  echo "round $r/$ROUNDS: peers" >&2
  bash "$PEER" >"$OUT/peer.$r" 2>"$OUT/peer.$r.err" || { cat "$OUT/peer.$r.err" >&2; exit 1; }
  echo "round $r/$ROUNDS: urcan bench --json" >&2
  "$BIN" bench --json >"$OUT/urcan.$r"
done
LOAD=$(cut -d' ' -f1-3 /proc/loadavg)
CPU=$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')
python3 - "$OUT" "$ROUNDS" "$(date -u +%Y-%m-%dT%H:%MZ)" "$(nproc)" "$CPU" "$LOAD" <<'EOF'
import json, re, statistics, sys
out, rounds, date, nproc, cpu, load = sys.argv[1], int(sys.argv[2]), *sys.argv[3:]
peer = {"ik": [], "fk": [], "rnea": [], "crba": []}
ours = {"ik": [], "fk": [], "rnea": [], "crba": []}
keys = {"ik": "ik_all_ns", "fk": "fk_ns", "rnea": "rnea_ns", "crba": "mass_matrix_ns"}
for r in range(1, rounds + 1):
    text = open(f"{out}/peer.{r}").read()
    peer["ik"] += [float(x) for x in re.findall(r"ur_kin inverse: ([0-9.]+) ns", text)]
    peer["fk"] += [float(x) for x in re.findall(r"ur_kin forward: ([0-9.]+) ns", text)]
    for a, b in re.findall(r"pinocchio rnea ([0-9.]+) ns, crba ([0-9.]+) ns", text):
        peer["rnea"].append(float(a))
        peer["crba"].append(float(b))
    u = json.loads(open(f"{out}/urcan.{r}").read())
    for k, j in keys.items():
        ours[k].append(float(u[j]))
goal = {"ik": 0.5, "fk": 0.5, "rnea": 0.25, "crba": 0.5}
name = {"ik": "all-solution IK vs ur_kinematics inverse", "fk": "FK vs ur_kinematics forward",
        "rnea": "RNEA vs Pinocchio rnea", "crba": "mass matrix vs Pinocchio crba"}
print(f"{date}, nproc {nproc}, {cpu}, load average {load} (after), {rounds} round(s), medians")
print(f"{'op':<6} {'urcan ns':>10} {'peer ns':>10} {'ratio':>7} {'goal':>6}  {'':<4} what")
ok = True
for k in ["ik", "fk", "rnea", "crba"]:
    if not peer[k] or not ours[k]:
        print(f"{k:<6} missing measurements", file=sys.stderr)
        sys.exit(1)
    u, p = statistics.median(ours[k]), statistics.median(peer[k])
    ratio = u / p
    met = ratio <= goal[k]
    ok &= met
    print(f"{k:<6} {u:>10.1f} {p:>10.1f} {ratio:>7.3f} {goal[k]:>6.2f}  {'met' if met else 'NOT':<4} {name[k]}")
    print(f"{'':<6} urcan {', '.join(f'{x:.0f}' for x in ours[k])} / peer {', '.join(f'{x:.0f}' for x in peer[k])}")
EOF

#!/usr/bin/env bash
# The cycle's timing against the machine's own latency floor: urcan's SYNC lateness (how late
# each SYNC leaves against its ideal grid, `urcan demo --serve`: the bridge on the wall clock
# against the emulated drives on the in-process bus) beside cyclictest's wake-up latency at the
# same period and SCHED_FIFO priority, one right after the other, first on a quiet machine and
# then with stress-ng loading every CPU. A benchmark, never a test: it prints what this machine
# did, with its load.
#
# Usage: scripts/rt-bench.sh [SECONDS]      (default 20, per measurement)
# Env:   URCAN_BIN       a prebuilt urcan (default: cargo build --release, target/release/urcan)
#        RT_BENCH_TIMER  timerfd (default: the cycle thread, with --rt) or tokio (the former
#                        timing: tokio's millisecond wheel on the main runtime, no --rt)
#        RT_BENCH_LOAD   both (default), quiet or stress
#        RT_BENCH_PRIO   SCHED_FIFO priority of both (default 80, [rt]'s default)
#
# Output: a table, then as the last line one JSON object
#   {"seconds": S, "urcan_sync_lateness_us": {"p50","p99","max"},
#    "cyclictest_latency_us": {"p50","p99","max"}, "load": "..."}
# for the first phase run (quiet, unless RT_BENCH_LOAD=stress); "load" names the phase and the
# loadavg before it (the machine may be shared). Goal: urcan's p99 within 2x and its maximum
# within 3x of cyclictest's.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# shellcheck source=scripts/lib.sh
. "$ROOT/scripts/lib.sh"
SECONDS_EACH=${1:-20}
case $SECONDS_EACH in ''|*[!0-9]*|0) urcan_die "SECONDS must be a whole number > 0, not '$SECONDS_EACH'" ;; esac
TIMER=${RT_BENCH_TIMER:-timerfd}
LOAD=${RT_BENCH_LOAD:-both}
PRIO=${RT_BENCH_PRIO:-80}
case $TIMER in timerfd) RT_ARGS=(--timer timerfd --rt) ;; tokio) RT_ARGS=(--timer tokio) ;;
  *) urcan_die "RT_BENCH_TIMER must be timerfd or tokio, not '$TIMER'" ;; esac
case $LOAD in both) PHASES=(quiet stress) ;; quiet|stress) PHASES=("$LOAD") ;;
  *) urcan_die "RT_BENCH_LOAD must be both, quiet or stress, not '$LOAD'" ;; esac
command -v cyclictest >/dev/null || urcan_die "no cyclictest (rt-tests): run scripts/deps.sh"
command -v stress-ng >/dev/null || urcan_die "no stress-ng: run scripts/deps.sh"
BIN=${URCAN_BIN:-}
if [ -z "$BIN" ]; then
  (cd "$ROOT" && cargo build --release -q --bin urcan)
  BIN=$ROOT/target/release/urcan
fi
OUT=$(mktemp -d)
# The config: config/ur5.toml with the benchmark's priority in [rt]; cyclictest wakes at its SYNC
# period (`urcan busload` prints it).
CFG=$OUT/rt.toml
{ cat "$ROOT/config/ur5.toml"; printf '\n[rt]\npriority = %s\n' "$PRIO"; } >"$CFG"
PERIOD=$("$BIN" busload --config "$CFG" --json | python3 -c 'import json,sys; print(json.load(sys.stdin)["period_us"])')
STRESS=
cleanup() {
  if [ -n "$STRESS" ]; then kill "$STRESS" 2>/dev/null || true; wait "$STRESS" 2>/dev/null || true; fi
  rm -rf "$OUT"
}
trap cleanup EXIT

measure() { # PHASE: cyclictest, then urcan, both for SECONDS_EACH
  local phase=$1
  echo "loadavg $(cut -d' ' -f1-3 /proc/loadavg) before," >"$OUT/$phase.load"
  if [ "$phase" = stress ]; then
    # One CPU hog per CPU at normal priority: what a busy machine does beside the cycle.
    stress-ng --cpu "$(nproc)" --timeout $((2 * SECONDS_EACH + 30))s --quiet >/dev/null 2>&1 &
    STRESS=$!
    sleep 1
  fi
  urcan_log "$phase: cyclictest -m -p $PRIO -i $PERIOD for ${SECONDS_EACH}s"
  cyclictest -m -p "$PRIO" -i "$PERIOD" -t 1 -q -D "${SECONDS_EACH}s" -h 20000 >"$OUT/$phase.cyclic" 2>"$OUT/$phase.cyclic.err" ||
    { cat "$OUT/$phase.cyclic.err" >&2; urcan_die "cyclictest failed"; }
  urcan_log "$phase: urcan demo --serve --duration $SECONDS_EACH ${RT_ARGS[*]}"
  "$BIN" demo --serve --config "$CFG" --socket "$OUT/urcan.sock" --duration "$SECONDS_EACH" --json \
    "${RT_ARGS[@]}" >"$OUT/$phase.urcan" 2>"$OUT/$phase.urcan.err" ||
    { tail -20 "$OUT/$phase.urcan.err" >&2; urcan_die "urcan demo --serve failed"; }
  grep -o 'emulated drives: rt: .*' "$OUT/$phase.urcan.err" >"$OUT/$phase.rt" || true
  echo "loadavg $(cut -d' ' -f1-3 /proc/loadavg) after" >>"$OUT/$phase.load"
  if [ -n "$STRESS" ]; then kill "$STRESS" 2>/dev/null || true; wait "$STRESS" 2>/dev/null || true; STRESS=; fi
}

for p in "${PHASES[@]}"; do measure "$p"; done

python3 - "$OUT" "$SECONDS_EACH" "$TIMER" "$PRIO" "$PERIOD" "$(date -u +%Y-%m-%dT%H:%MZ)" "$(nproc)" \
  "$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')" "$(uname -r)" "${PHASES[@]}" <<'PY'
import json, os, re, sys
out, secs, timer, prio, period, date, nproc, cpu, kernel, *phases = sys.argv[1:]

def cyclictest(path):
    """p50/p99/max from cyclictest's histogram (-h: one line per µs, 'latency count')."""
    counts, mx, overflow = {}, None, 0
    for line in open(path):
        m = re.match(r"^(\d+)\s+(\d+)\s*$", line)
        if m:
            counts[int(m.group(1))] = counts.get(int(m.group(1)), 0) + int(m.group(2))
        m = re.match(r"^# Max Latencies:\s+(\d+)", line)
        if m:
            mx = int(m.group(1))
        m = re.match(r"^# Histogram Overflows:\s+(\d+)", line)
        if m:
            overflow = int(m.group(1))
    n = sum(counts.values()) + overflow
    if n == 0:
        sys.exit(f"rt-bench: no samples in {path}")
    def q(p):
        rank = round((n - 1) * p)
        seen = 0
        for v in sorted(counts):
            seen += counts[v]
            if seen > rank:
                return float(v)
        return float(mx)
    return {"p50": q(0.5), "p99": q(0.99), "max": float(mx if mx is not None else max(counts))}, n

rows, first = [], None
for ph in phases:
    c, n = cyclictest(f"{out}/{ph}.cyclic")
    lines = [l for l in open(f"{out}/{ph}.urcan") if l.strip().startswith("{")]
    if not lines:
        sys.exit(f"rt-bench: urcan printed no report for {ph}")
    r = json.loads(lines[-1])
    u = {k: float(r["sync_lateness_us"][k]) for k in ("p50", "p99", "max")}
    load = " ".join(open(f"{out}/{ph}.load").read().split("\n")).strip()
    rt = ["cycle: " + l for l in r.get("rt", [])]
    if os.path.exists(f"{out}/{ph}.rt"):
        rt += [l.strip() for l in open(f"{out}/{ph}.rt")]
    rows.append((ph, c, n, u, r, load, rt))
    if first is None:
        first = {"seconds": int(secs), "urcan_sync_lateness_us": u, "cyclictest_latency_us": c,
                 "load": f"{ph}" + (" (stress-ng --cpu %s beside)" % nproc if ph == "stress" else "") + f": {load}"}

print(f"rt-bench {date}: {nproc} CPUs, {cpu}, kernel {kernel}; period {period} us, SCHED_FIFO {prio}, {secs} s each; urcan timer {timer}")
print(f"{'load':<7} {'measured':<44} {'p50':>7} {'p99':>7} {'max':>7}  (us)")
for ph, c, n, u, r, load, rt in rows:
    print(f"{ph:<7} {'cyclictest -m -p %s -i %s (%d wake-ups)' % (prio, period, n):<44} {c['p50']:>7.0f} {c['p99']:>7.0f} {c['max']:>7.0f}")
    print(f"{'':<7} {'urcan SYNC lateness, %s (%d SYNCs)' % (timer, r['sync_lateness_us']['count']):<44} {u['p50']:>7.0f} {u['p99']:>7.0f} {u['max']:>7.0f}")
    p99r = u["p99"] / max(c["p99"], 1.0)
    maxr = u["max"] / max(c["max"], 1.0)
    print(f"{'':<7} {'urcan/cyclictest: p99 %.1fx (goal 2x), max %.1fx (goal 3x)' % (p99r, maxr)}")
    fault = f"; stopped by a fault: {r['fault']}" if r.get("fault") else ""
    print(f"{'':<7} jitter p99 {r['sync_jitter_us']['p99']:.0f} us; {r['tpdo_missing']} TPDOs missing{fault}; {load}")
    for l in rt:
        print(f"{'':<7} {l}")
print(json.dumps(first))
PY

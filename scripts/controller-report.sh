#!/usr/bin/env bash
# Every controller on both paths, with and without rigid feed-forward, per joint, at joint
# stiffness 1e4 / 2.5e4 / 5e4 / 1e5 N*m/rad (every joint's K scaled by the same factor; 5e4 is the
# shipped config/ur5.toml, tuned by the same search). Each other stiffness is re-tuned with
# `urcan tune` (the same procedure) so that every controller is compared at
# its own best gains. Writes docs/controllers.md. The stiffnesses run two at a time
# (URCAN_REPORT_JOBS); ~10 minutes on 2 cores.
#
# Progress goes to stderr: a redrawn bar on a terminal, a plain line every 30 s otherwise (done and
# total in closed-loop runs: a tune candidate counts 2, a `urcan sim` 1; elapsed, ETA, the last
# step finished). The urcan commands run with URCAN_PROGRESS=lines into per-step logs in the work
# directory, which the monitor reads for how far each running tune is.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
# URCAN_BIN: an urcan binary to use instead of building the release one.
if [ -n "${URCAN_BIN:-}" ]; then
    URCAN=$URCAN_BIN
else
    cargo build --release --bin urcan
    URCAN=target/release/urcan
fi
work=$(mktemp -d "${TMPDIR:-/tmp}/urcan-report.XXXXXX")
trap 'rm -rf "$work"' EXIT
ctls=(pd pd-motor sp sp-central pd-drive)
ks=(1e4 2.5e4 5e4 1e5)
# Candidates of each controller's grid (src/bridge/tune.rs; `urcan tune --json` says grid_size).
candidates() { case $1 in sp | sp-central) echo 120 ;; *) echo 30 ;; esac; }
total=0
for K in "${ks[@]}"; do
    if [ "$K" != 5e4 ]; then
        for c in "${ctls[@]}"; do total=$((total + 2 * $(candidates "$c"))); done
    fi
    total=$((total + ${#ctls[@]} * 4))
done
# One line per finished step, "UNITS TEXT", appended by the jobs (short appends are atomic).
progress=$work/progress
: >"$progress"
step_done() { echo "$1 $2" >>"$progress"; }

fmt_time() { local s=$1; printf '%d:%02d' $((s / 60)) $((s % 60)); }
# Units done: finished steps, plus how far each running tune is by its last progress line.
units_done() {
    local n f
    n=$(awk '{ s += $1 } END { print s + 0 }' "$progress")
    for f in "$work"/tune-*.log; do
        [ -e "$f" ] && [ ! -e "$f.done" ] || continue
        local d
        d=$(grep -o 'tune [a-z-]*: [0-9]*/' "$f" | tail -n 1 | sed 's/.*: \([0-9]*\)\//\1/' || true)
        n=$((n + 2 * ${d:-0}))
    done
    echo "$n"
}
monitor() {
    local start=$SECONDS last_line=-30 tty=0
    [ -t 2 ] && tty=1
    while :; do
        local done_u el eta pct last width=30 fill bar
        done_u=$(units_done)
        [ "$done_u" -le "$total" ] || done_u=$total
        el=$((SECONDS - start))
        if [ "$done_u" -gt 0 ]; then
            eta=$(fmt_time $((el * (total - done_u) / done_u)))
        else
            eta=?
        fi
        pct=$((100 * done_u / total))
        last=$(tail -n 1 "$progress" | cut -d' ' -f2-)
        if [ "$tty" = 1 ]; then
            fill=$((width * done_u / total))
            bar=$(printf '%*s' "$fill" '' | tr ' ' '=')$(printf '%*s' $((width - fill)) '')
            printf '\r\033[Kcontroller report [%s] %d/%d (%d %%) %s elapsed, ETA %s  %s' \
                "$bar" "$done_u" "$total" "$pct" "$(fmt_time "$el")" "$eta" "$last" >&2
        elif [ $((el - last_line)) -ge 30 ] || [ -e "$work/finished" ]; then
            printf 'controller report: %d/%d runs (%d %%), %s elapsed, ETA %s; last: %s\n' \
                "$done_u" "$total" "$pct" "$(fmt_time "$el")" "$eta" "${last:-none yet}" >&2
            last_line=$el
        fi
        if [ -e "$work/finished" ]; then
            [ "$tty" = 1 ] && printf '\n' >&2
            return 0
        fi
        sleep 1
    done
}
# One stiffness: re-tune (but at the shipped 5e4) and run every controller, path and
# feed-forward setting; one JSON line per run on stdout.
one_k() {
    local K=$1

    cfg="$work/k$K.toml"
    python3 - "$K" config/ur5.toml "$cfg" <<'PY'
import re, sys
k, src, dst = float(sys.argv[1]), sys.argv[2], sys.argv[3]
f = k / 5e4
text = open(src).read()
text = re.sub(r"^stiffness = ([0-9.e+-]+)$", lambda m: "stiffness = %r" % (float(m.group(1)) * f), text, flags=re.M)
open(dst, "w").write(text)
PY
    if [ "$K" != 5e4 ]; then
        for c in "${ctls[@]}"; do
            local log="$work/tune-$K-$c.log" note
            if URCAN_PROGRESS=lines "$URCAN" tune --config "$cfg" --controller "$c" --write "$cfg" >"$log" 2>&1; then
                note="tuned $c at K = $K"
            else
                note="no stable gains for $c at K = $K"
                echo "$note: $(tail -n 1 "$log")" >>"$work/notes"
            fi
            touch "$log.done"
            step_done $((2 * $(candidates "$c"))) "$note"
        done
    fi
    ff="$work/k$K-ff.toml"
    sed 's/^feed_forward = false$/feed_forward = true/' "$cfg" > "$ff"
    for c in "${ctls[@]}"; do
        for p in circle sine; do
            for mode in off on; do
                f=$cfg; [ $mode = on ] && f=$ff
                r=$(URCAN_LOG=warn URCAN_PROGRESS=off "$URCAN" sim --config "$f" --controller "$c" --trajectory "$p" --json 2>"$work/err$K" || true)
                [ -n "$r" ] || r=$(python3 -c 'import json, sys; print(json.dumps({"controller": sys.argv[1], "trajectory": sys.argv[2], "fault": open(sys.argv[3]).read().strip()[-200:] or "run failed"}))' "$c" "$p" "$work/err$K")
                echo "{\"k\":$K,\"ff\":\"$mode\",\"r\":$r}"
                step_done 1 "sim $c $p ff $mode at K = $K"
            done
        done
    done
}
jobs_max=${URCAN_REPORT_JOBS:-2}
monitor &
monitor_pid=$!
pids=()
for K in "${ks[@]}"; do
    while [ "$(jobs -rp | wc -l)" -ge $((jobs_max + 1)) ]; do wait -n; done
    one_k "$K" > "$work/k$K.jsonl" &
    pids+=($!)
done
wait "${pids[@]}"
touch "$work/finished"
wait "$monitor_pid"
[ ! -e "$work/notes" ] || cat "$work/notes" >&2
cat "$work"/k*.jsonl > "$work/results.jsonl"
python3 - "$work/results.jsonl" > docs/controllers.md <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
def rms(x): return x["r"].get("rms_tracking_error_rad")
print("# Controller comparison\n")
print("Generated by `scripts/controller-report.sh`: `urcan sim` (the real master and emulated drives over")
print("the in-process bus, virtual clock), each controller at its own tuned gains (`urcan tune`, 20 %")
print("bandwidth margin). RMS link tracking error in mrad over all joints; the ratio is against the")
print("better of `pd` and `pd-motor` at the same stiffness, path and feed-forward setting.\n")
for K in sorted({r["k"] for r in rows}):
    print(f"## K = {K:g} N*m/rad\n")
    print("| controller | path | feed-forward | RMS (mrad) | ratio vs best PD | max (mrad) | residual (mrad) | J1 | J2 | J3 | J4 | J5 | J6 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for p in ["circle", "sine"]:
        for ff in ["off", "on"]:
            sel = [r for r in rows if r["k"] == K and r["r"].get("trajectory") == p and r["ff"] == ff]
            pds = [rms(r) for r in sel if r["r"].get("controller") in ("pd", "pd-motor") and rms(r) is not None and not r["r"].get("fault")]
            best = min(pds) if pds else None
            for r in sel:
                x = r["r"]
                if x.get("fault") or rms(r) is None:
                    print(f"| {x.get('controller')} | {p} | {ff} | fault: {x.get('fault')} | | | | | | | | | |")
                    continue
                ratio = f"{rms(r)/best:.2f}" if best else "-"
                pj = " | ".join(f"{v*1e3:.3f}" for v in x["rms_per_joint_rad"])
                print(f"| {x['controller']} | {p} | {ff} | {rms(r)*1e3:.3f} | {ratio} | {x['max_tracking_error_rad']*1e3:.3f} | {x['residual_error_rad']*1e3:.4f} | {pj} |")
    print()
PY
echo "wrote docs/controllers.md" >&2

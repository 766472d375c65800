#!/usr/bin/env bash
# A tick seen from the scheduler (docs/performance.md, "The sim's path from the last
# answer to the next state"):
#
#   benches/sim_path.sh RATE [SCENARIO [sim-process run options...]]
#
# runs `sim-process run SCENARIO --rate-hz RATE` with a deadline of one
# period, records every CPU's scheduler events for 2 s from 3 s in
# (`perf sched record -a`: root, or perf_event_paranoid <= -1), and prints,
# from `perf sched timehist -w`, the sim's runs that end in its ring (the
# wake-up of 8 or more robot processes): from the last answer that woke it
# to the end of the ring, the stretch of the tick the robots wait on; the
# robot processes' runs; and the run's missed ratio and round trip. Where
# the sim slept on a share of the physics step that its helper thread
# held (from 512 robots), the run the helper woke continues the path, the
# sleep included.
# SCENARIO defaults to scenarios/swarm-1024.toml. BIN=DIR takes the
# binaries from DIR (default target/release: `cargo build --release`
# first). Builds to compare run one after another, interleaved.
set -euo pipefail
if [[ $# -lt 1 ]]; then
    sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
fi
. "$(dirname "$0")/support/common.sh"
RATE=$1
if ! [[ $RATE =~ ^[0-9]+([.][0-9]+)?$ ]] || [[ $RATE =~ ^0+([.]0*)?$ ]]; then
    die "RATE must be a positive number of ticks a second, not '$RATE'"
fi
ROOT=$(cd "$(dirname "$0")/.." && pwd)
# paths as given, from where the script was started (or from the
# repository's root)
SCENARIO=${2:-$ROOT/scenarios/swarm-1024.toml}
[[ -f $SCENARIO || ! -f $ROOT/$SCENARIO ]] || SCENARIO=$ROOT/$SCENARIO
[[ -f $SCENARIO ]] || die "no scenario $SCENARIO"
SCENARIO=$(cd "$(dirname "$SCENARIO")" && pwd)/$(basename "$SCENARIO")
shift $(($# < 2 ? $# : 2))
BIN=${BIN:-$ROOT/target/release}
[[ -d $BIN ]] || die "no directory $BIN"
BIN=$(cd "$BIN" && pwd)
cd "$ROOT"
need_binaries "$BIN"
for tool in perf python3; do
    command -v "$tool" > /dev/null || die "$tool is not installed (apt-get install linux-perf python3)"
done
WORK=$(mktemp -d /tmp/gyroswarm-path.XXXXXX)
DEADLINE=$(python3 -c "print(round(1e6 / $RATE))")
# long enough for the 3 s wait and the 2 s window
TICKS=$(python3 -c "print(int($RATE * 8))")
"$BIN/sim-process" run "$SCENARIO" --rate-hz "$RATE" --deadline-us "$DEADLINE" --ticks "$TICKS" \
    --out "$WORK/run" "$@" > "$WORK/run.log" 2>&1 &
SIM=$!
sleep 3
if ! perf sched record -a -o "$WORK/sched.data" -- sleep 2 > "$WORK/perf.log" 2>&1; then
    cat "$WORK/perf.log" >&2
    die "perf sched record failed (root, or perf_event_paranoid <= -1)"
fi
if ! perf sched timehist -i "$WORK/sched.data" -w > "$WORK/timehist.txt" 2> "$WORK/timehist.log"; then
    cat "$WORK/timehist.log" >&2
    die "perf sched timehist failed"
fi
rm -f "$WORK/sched.data"
wait "$SIM" || { tail -5 "$WORK/run.log" >&2; die "the run failed"; }
SIM=
python3 - "$WORK/timehist.txt" "$WORK/run/summary.json" << 'EOF'
import json, re, sys

sim, robots = [], []
wakes = 0
# the sim's path so far: a run that the physics helper woke (the sim slept
# on a share the helper held) continues the path, its sleep included; the
# helper's wake-up must fall in the sleep just before that run
path_us, helper_woke_at = 0.0, None
for line in open(sys.argv[1]):
    m = re.match(r"\s*([\d.]+)\s+\[\d+\]\s+(\S+)\s+(.*)$", line)
    if not m:
        continue
    at, task, rest = m.groups()
    at_us = float(at) * 1e6
    if "awakened:" in rest:
        if task.startswith("sim-process") and "robot-process" in rest:
            wakes += 1
        if task.startswith("physics") and "sim-process" in rest:
            helper_woke_at = at_us
        continue
    f = rest.split()
    try:
        wait_us, delay_us, run_us = (float(x) * 1e3 for x in f[:3])
    except (IndexError, ValueError):
        continue
    if task.startswith("sim-process"):
        start_us = at_us - run_us
        slept_from_us = start_us - wait_us - delay_us
        chained = helper_woke_at is not None and slept_from_us - 5 <= helper_woke_at <= start_us + 5
        path_us = path_us + wait_us + delay_us + run_us if chained else run_us
        helper_woke_at = None
        if wakes >= 8:
            sim.append(path_us)
            path_us = 0.0
        wakes = 0
    elif task.startswith("robot-process"):
        robots.append(run_us)


def pct(v):
    if not v:
        return "none"
    v = sorted(v)
    q = lambda p: v[int(p * (len(v) - 1))]
    return f"n {len(v)}, p10 {q(0.1):.0f}, p50 {q(0.5):.0f}, p90 {q(0.9):.0f} µs"


if not sim:
    sys.exit("sim_path.sh: no run of the sim ended in a ring of 8 or more robot processes")
print("the sim, last answer to end of ring:", pct(sim))
print("a robot process's run:", pct(robots))
s = json.load(open(sys.argv[2]))
d = s.get("deadline")
if not d or not s.get("latency_us"):
    sys.exit("sim_path.sh: the run has no deadline or latency figures (robot processes over shared memory, realtime)")
print(
    f"missed {d['missed_ratio']:.3g}, {d['skipped_periods']} periods skipped, "
    f"round trip p50 {s['latency_us']['round_trip']['p50']:.0f} µs"
)
EOF

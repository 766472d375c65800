#!/usr/bin/env bash
# The robot processes' CPU per robot-tick, and the sim's main thread per
# tick, in a real run (docs/performance.md, "Against the law's own time"):
#
#   benches/cpu_per_robot.sh G RATE [SCENARIO [sim-process run options...]]
#
# runs `sim-process run SCENARIO --robots-per-process G --rate-hz RATE` with
# a deadline of one period for 12 s, reads /proc/PID/schedstat of every
# robot process and of the sim's main thread over 5 s from 4 s in, and
# prints the CPU each spent per tick (robots: per robot-tick) with the
# run's missed ratio and round trip. Ticks are the window's periods less
# the run's share of skipped ones (before 2026-12-24 every period counted
# as a tick: printed beside it when periods were skipped); the sim's
# figure is also given without the pacer's spin (the run's mean a tick,
# summary.json's deadline.pacer_spin_us). SCENARIO defaults to
# scenarios/swarm-1024.toml. BIN=DIR takes the binaries from DIR (default
# target/release: `cargo build --release` first). Builds to compare run
# one after another, interleaved: the machine's noise moves single runs.
set -euo pipefail
if [[ $# -lt 2 ]]; then
    sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
fi
G=$1
RATE=$2
SCENARIO=${3:-scenarios/swarm-1024.toml}
shift $(($# < 3 ? $# : 3))
cd "$(dirname "$0")/.."
. benches/support/common.sh
BIN=${BIN:-target/release}
WORK=$(mktemp -d /tmp/gyroswarm-cpu.XXXXXX)
DEADLINE=$(python3 -c "print(int(1e6 / $RATE))")
"$BIN/sim-process" run "$SCENARIO" --robots-per-process "$G" --rate-hz "$RATE" \
    --deadline-us "$DEADLINE" --ticks $((RATE * 12)) --out "$WORK" "$@" > "$WORK/log" 2>&1 &
SIM=$!
sleep 4
PIDS=$(pgrep -P "$SIM" -f robot-process || true)
if [[ -z $PIDS ]]; then
    echo "no robot process running 4 s in; the sim said:" >&2
    cat "$WORK/log" >&2
    exit 1
fi
robots_ns() {
    local s=0 v
    for p in $PIDS; do
        v=$(cut -d' ' -f1 "/proc/$p/schedstat" 2>/dev/null || echo 0)
        s=$((s + v))
    done
    echo "$s"
}
sim_ns() { cut -d' ' -f1 "/proc/$SIM/task/$SIM/schedstat"; }
t0=$(date +%s%N); c0=$(robots_ns); s0=$(sim_ns)
sleep 5
t1=$(date +%s%N); c1=$(robots_ns); s1=$(sim_ns)
wait "$SIM"
SIM=
python3 - "$t0" "$t1" "$c0" "$c1" "$s0" "$s1" "$RATE" "$G" "$WORK/summary.json" <<'PY'
import json, sys
t0, t1, c0, c1, s0, s1, rate, g = (float(x) for x in sys.argv[1:9])
s = json.load(open(sys.argv[9]))
lat, d, robots = s["latency_us"], s["deadline"], s["robots"]
periods = (t1 - t0) / 1e9 * rate
# the ticks run in the window: its periods less the run's share skipped
if s["ticks"] == 0:
    sys.exit("the run ran no tick")
ran = s["ticks"] / (s["ticks"] + d["skipped_periods"])
ticks = periods * ran
robot_ns = (c1 - c0) / ticks / robots
sim_us = (s1 - s0) / ticks / 1000
per_period = (
    f" (per period, as counted before: {(c1 - c0) / periods / robots:.0f} ns and {(s1 - s0) / periods / 1000:.0f} us)"
    if d["skipped_periods"]
    else ""
)
# a build before the pacer counted its spin does not report it
spin = d.get("pacer_spin_us")
unspun = f", {sim_us - spin:.0f} us without the pacer's spin of {spin:.0f} us" if spin is not None else ""
print(
    f"G={int(g)} rate={rate:.0f} Hz: robot CPU per robot-tick {robot_ns:.0f} ns; "
    f"sim main thread per tick {sim_us:.0f} us{unspun}{per_period}; missed {d['missed_ratio']:.2e}, "
    f"{d['skipped_periods']} periods skipped; round trip p50 {lat['round_trip']['p50']:.0f} us; "
    f"robot_compute p50 {lat['robot_compute']['p50'] * 1000:.0f} ns"
)
PY

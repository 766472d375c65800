#!/usr/bin/env bash
# Instructions a robot process executes per robot-tick, counted by
# callgrind (docs/performance.md, "Instructions per robot-tick"): a count the machine's
# noise does not move, for comparing builds.
#
#   benches/ir_per_robot.sh G [TICKS [SCENARIO]]
#
# runs `sim-process run SCENARIO --robots-per-process G --clock lockstep`
# twice, for 20 and for 20 + TICKS ticks (TICKS defaults to 200), with
# each robot process under `valgrind --tool=callgrind`, and prints the
# difference per robot-tick: the whole process and the inclusive counts
# of what a tick runs through (the law, the lookups, the tag, the send).
# Start-up cancels out. SCENARIO defaults to scenarios/swarm-1024.toml.
# BIN=DIR takes the binaries from DIR (default target/release). Needs
# valgrind (apt-get install valgrind). Valgrind has no AVX-512: BLAKE3
# takes a narrower path there, so the tag's count is not the native one;
# and it counts each step of a `rep stos`/`rep movs` as an instruction.
# VALGRIND_OPTS=--cache-sim=yes adds the simulated caches' misses. With
# several robot processes, their start-up (polling for the obstacle table
# and the first state) differs between the two runs: the whole then moves
# by some 10 %, the parts do not.
set -euo pipefail
if [[ $# -lt 1 ]]; then
    sed -n '2,21p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
fi
G=$1
TICKS=${2:-200}
SCENARIO=${3:-scenarios/swarm-1024.toml}
. "$(dirname "$0")/support/callgrind.sh"
[[ $G =~ ^[1-9][0-9]*$ ]] || die "G must be a positive number of robots a process, not '$G'"
[[ $TICKS =~ ^[1-9][0-9]*$ ]] || die "TICKS must be a positive number of ticks, not '$TICKS'"
cd "$(dirname "$0")/.."
need_tools
BIN=${BIN:-target/release}
need_binaries "$BIN"
BIN=$(cd "$BIN" && pwd)
WORK=$(mktemp -d /tmp/gyroswarm-ir.XXXXXX)
# the sim starts the robot-process next to it: here, callgrind around the real one
cp "$BIN/sim-process" "$WORK/"
cat > "$WORK/robot-process" <<W
#!/usr/bin/env bash
exec valgrind --tool=callgrind --callgrind-out-file=$WORK/cg.\$GYROSWARM_IR_RUN.%p "$BIN/robot-process" "\$@"
W
chmod +x "$WORK/robot-process"
for run in 20 $((20 + TICKS)); do
    mkdir "$WORK/out$run"
    run_sim "the run of $run ticks" "$WORK/log$run" env GYROSWARM_IR_RUN="$run" "$WORK/sim-process" run \
        "$SCENARIO" --robots-per-process "$G" --clock lockstep --ticks "$run" --out "$WORK/out$run"
    # callgrind writes its file when its process exits: every robot
    # process's, or the counts would come out short
    want=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['processes'])" "$WORK/out$run/summary.json")
    got=$(find "$WORK" -maxdepth 1 -name "cg.$run.*" -size +0 | wc -l)
    [[ $got -eq $want ]] || die "$got callgrind files from the run of $run ticks, for $want robot processes"
done
python3 - "$WORK" "$TICKS" "$G" <<'PY'
import glob, json, re, subprocess, sys
work, ticks, g = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
# (label, function as callgrind names it)
parts = [
    ("the state's handling (Served::on_state)", "robot_process::serving::Served::on_state"),
    ("  command_in: the law with its lists", "robot_process::controller::local::LocalController::command_in"),
    ("    the law (control)", "gyroswarm_law::control::control"),
    ("    the robots' lookup (gather_listed)", "gyroswarm_law::grid::Neighbourhood::gather_listed"),
    ("  the tag (Key::tag)", "robot_process::transport::auth::Key::tag"),
    # (with the copy into the loan in builds before 2026-12-20's last)
    ("the send (Ports::send)", "robot_process::process::Ports::send"),
]
events = ["Ir"]
def counts(run):
    global events
    total, inc = [], {f: 0 for _, f in parts}
    for f in glob.glob(f"{work}/cg.{run}.*"):
        best = {fn: 0 for fn in inc}
        out = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", "--auto=no", f],
                             capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Events shown:"):
                events = line.split()[2:]
            if "PROGRAM TOTALS" in line:
                # one column an event: a count with its share, or "." for none
                cols = line.split("PROGRAM TOTALS")[0].split()
                nums = [0 if c == "." else int(c.replace(",", "")) for c in cols if not c.startswith("(")]
                total = [a + b for a, b in zip(total, nums)] if total else nums
                continue
            m = re.match(r"\s*([\d,]+)\s+(\([^)]*\)\s+)?(.*)", line)
            if not m:
                continue
            n, rest = int(m.group(1).replace(",", "")), m.group(3)
            for fn in inc:
                # a function with code from several source files (its
                # own, inlined ones) comes as one line a file and one for
                # the whole, the largest
                if re.search(r":" + re.escape(fn) + r"( \[.*)?$", rest):
                    best[fn] = max(best[fn], n)
        for fn in inc:
            inc[fn] += best[fn]
    return total, inc
(t0, i0), (t1, i1) = counts(20), counts(20 + ticks)
robots = json.load(open(f"{work}/out20/summary.json"))["robots"]
n = ticks * robots
print(f"{ticks} ticks of {robots} robots, {g} a process: instructions per robot-tick")
print(f"{'the whole of the robot processes':44s} {(t1[0] - t0[0]) / n:8.0f}")
for label, fn in parts:
    # a part this build does not run through (or runs only at start-up)
    if i1[fn] != i0[fn]:
        print(f"{label:44s} {(i1[fn] - i0[fn]) / n:8.0f}")
if len(events) > 1:
    # with VALGRIND_OPTS=--cache-sim=yes: the simulated caches' events too
    print("the whole, per robot-tick, by event: " + ", ".join(
        f"{e} {(b - a) / n:.1f}" for e, a, b in zip(events, t0, t1)))
PY

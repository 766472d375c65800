#!/usr/bin/env bash
# Instructions the sim's exchange with its robot processes executes per
# tick, counted by callgrind (docs/performance.md, "One hash for a short sample"): a
# count the machine's noise does not move, for comparing builds.
#
#   benches/ir_sim_tick.sh [TICKS [SCENARIO [sim-process run options...]]]
#
# runs `sim-process run SCENARIO --clock lockstep OPTIONS` under
# `valgrind --tool=callgrind` twice, for 20 and for 20 + TICKS ticks
# (TICKS defaults to 300), the robot processes natively, and prints the
# difference per tick of the exchange (`IpcSource::exchange`, inclusive:
# the state's publication, the commands' receipt, their tags' check and
# their taking), of the tags' check (`Key::verifies`) and of the
# histograms' records (`record_n_inner`, wherever they are made: since
# 2026-12-25 the last tick's are made inside the exchange, once the next
# state is out, docs/performance.md, "The sim's path from the last answer to the next
# state"). Start-up cancels out; the run's figures, whose cost grows with the ticks, are not
# in the exchange. SCENARIO defaults to scenarios/paper.toml. BIN=DIR takes
# the binaries from DIR (default target/release). Needs valgrind.
# Example: benches/ir_sim_tick.sh 300 scenarios/paper.toml --robots 16
set -euo pipefail
if [[ ${1:-} == -h || ${1:-} == --help ]]; then
    sed -n '2,20p' "$0" | sed 's/^# \{0,1\}//'
    exit 0
fi
TICKS=${1:-300}
SCENARIO=${2:-scenarios/paper.toml}
shift $(($# < 2 ? $# : 2))
. "$(dirname "$0")/support/callgrind.sh"
[[ $TICKS =~ ^[1-9][0-9]*$ ]] || die "TICKS must be a positive number of ticks, not '$TICKS'"
# paths as given, from where the script was started (the default from the
# repository's root)
[[ -f $SCENARIO || ! -f "$(dirname "$0")/../$SCENARIO" ]] || SCENARIO="$(dirname "$0")/../$SCENARIO"
[[ -f $SCENARIO ]] || die "no scenario $SCENARIO"
SCENARIO=$(cd "$(dirname "$SCENARIO")" && pwd)/$(basename "$SCENARIO")
BIN=${BIN:-$(dirname "$0")/../target/release}
[[ -d $BIN ]] || die "no directory $BIN"
BIN=$(cd "$BIN" && pwd)
cd "$(dirname "$0")/.."
need_tools
need_binaries "$BIN"
WORK=$(mktemp -d /tmp/gyroswarm-irsim.XXXXXX)
for run in 20 $((20 + TICKS)); do
    run_sim "the run of $run ticks" "$WORK/log$run" valgrind --tool=callgrind \
        --callgrind-out-file="$WORK/cg.$run" "$BIN/sim-process" run "$SCENARIO" --clock lockstep \
        --ticks "$run" --out "$WORK/out$run" "$@"
    callgrind_annotate --inclusive=yes --threshold=100 --auto=no "$WORK/cg.$run" >"$WORK/inc.$run"
done
python3 - "$WORK" "$TICKS" <<'PY'
import json, re, sys
work, ticks = sys.argv[1], int(sys.argv[2])
parts = [
    ("the exchange (IpcSource::exchange)", r"ipc::IpcSource::exchange \["),
    # (Key::verify_all in builds before the records of 2026-12-22)
    ("  the tags' check (Key::verifies)", r"auth::Key::(verifies|verify_all) \["),
    ("the histograms' records (record_n_inner)", r"Histogram<T>::record_n_inner \["),
]
def counts(run):
    best = [0] * len(parts)
    for line in open(f"{work}/inc.{run}"):
        m = re.match(r"\s*([\d,]+)\s+(\([^)]*\)\s+)?(.*)", line)
        if not m:
            continue
        n = int(m.group(1).replace(",", ""))
        for k, (_, pat) in enumerate(parts):
            # a function inlined into several places comes once a place
            # and once for the whole, the largest
            if re.search(pat, m.group(3)):
                best[k] = max(best[k], n)
    return best
a, b = counts(20), counts(20 + ticks)
for (label, _), y in zip(parts, b):
    # a name this build does not have (renamed, inlined away) would read 0
    if y == 0:
        sys.exit(f"ir_sim_tick.sh: no {label.strip()} in callgrind's output: is this a multi-process run?")
s = json.load(open(f"{work}/out20/summary.json"))
print(f"{ticks} ticks of {s['robots']} robots in {s.get('processes', 'no')} robot processes: instructions per tick")
for (label, _), x, y in zip(parts, a, b):
    print(f"{label:44s} {(y - x) / ticks:10.0f}")
PY
